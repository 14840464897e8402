"""The one resumable stage runner (world model, CVAE, encoder): a resume after a kill logs each step once."""

from __future__ import annotations

import json

import pytest
import torch

from lpdt.learners.stage import run_stage
from lpdt.runs import read_metrics


class Killed(RuntimeError):
    pass


def _stage(run_dir, steps, kill_at=None):
    torch.manual_seed(0)
    module = torch.nn.Linear(3, 1)
    opt = torch.optim.SGD(module.parameters(), lr=0.1)
    x = torch.ones(4, 3)

    def step_fn(rng):
        step_fn.calls += 1
        if kill_at is not None and step_fn.calls == kill_at:
            raise Killed
        loss = (module(x) - float(rng.normal())).pow(2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
        return {"loss": float(loss.detach())}

    step_fn.calls = 0
    run_stage("enc", run_dir, module, opt, steps, step_fn, seed=0, ckpt_every=3, log_every=1,
              device=torch.device("cpu"), progress=False)
    return module


def test_a_stage_killed_between_a_log_line_and_its_checkpoint_resumes_with_each_step_logged_once(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics.jsonl").write_text(json.dumps({"step": 0, "stage": "other", "stage_step": 9, "loss": 1.0}) + "\n")
    with pytest.raises(Killed):  # steps 1-4 logged, checkpoint at 3: killed during step 5
        _stage(run, steps=6, kill_at=5)
    logged = [r["stage_step"] for r in read_metrics(run / "metrics.jsonl") if r.get("stage") == "enc"]
    assert logged == [1, 2, 3, 4]
    resumed = _stage(run, steps=6)  # resumes from step 3's checkpoint: steps 4-6 again
    recs = read_metrics(run / "metrics.jsonl")
    mine = [r for r in recs if r.get("stage") == "enc"]
    assert [r["stage_step"] for r in mine if "loss" in r] == [1, 2, 3, 4, 5, 6]  # step 4 once: the kill's line dropped
    assert [r for r in mine if "stage_train_s" in r] == [mine[-1]]  # one closing record, last
    assert [r for r in recs if r.get("stage") == "other"] == [{"step": 0, "stage": "other", "stage_step": 9,
                                                               "loss": 1.0}]  # another stage's records kept
    # and it is the same stage as one never killed: same losses, same weights
    whole = tmp_path / "whole"
    whole.mkdir()
    ref = _stage(whole, steps=6)
    ref_losses = [r["loss"] for r in read_metrics(whole / "metrics.jsonl") if "loss" in r]
    assert [r["loss"] for r in mine if "loss" in r] == pytest.approx(ref_losses, rel=1e-6)
    assert torch.equal(resumed.weight, ref.weight)
