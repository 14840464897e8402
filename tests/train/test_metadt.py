"""Meta-DT's two stages inside ``lpdt train``: world model (logged, checkpointed, resumable), then the policy."""

from __future__ import annotations

import json

import pytest
import torch

import lpdt.train.loop as loop
from lpdt.errors import ConfigError
from lpdt.runs import load_run
from lpdt.runs.checkpoint import find_checkpoint
from tests.models.test_metadt import metadt_cfg, toy_store  # noqa: F401  (fixture)


def _records(run):
    return loop.read_metrics(run / "metrics.jsonl")


def test_both_stages_run_log_and_checkpoint(tmp_path, toy_store):  # noqa: F811
    run = loop.train(metadt_cfg(tmp_path), progress=False)
    recs = _records(run)
    wm = [r for r in recs if r.get("stage") == "worldmodel" and "wm_loss" in r]
    assert [r["stage_step"] for r in wm] == [2, 4, 6] and all(r["step"] == 0 for r in wm)
    assert {"wm_reward_mse", "wm_state_mse", "stage_steps_per_s"} <= set(wm[0])  # the shared stage runner's keys
    assert [r for r in recs if "stage_train_s" in r][-1]["stage_train_s"] > 0
    assert [r["step"] for r in recs if "loss" in r] == [1, 2, 3, 4]  # the policy's own records
    assert find_checkpoint(run / "worldmodel").name == "step_00000006"
    params = json.loads((run / "params.json").read_text())
    assert params["world_model"] > 0 and params["trainable"] > 0
    with pytest.raises(ConfigError, match="already has checkpoints"):
        loop.train(metadt_cfg(tmp_path), progress=False)


@pytest.mark.parametrize("backbone", ["scratch", "gpt2"])
def test_checkpoint_round_trip_gives_identical_outputs(tmp_path, toy_store, lm_dirs, backbone):  # noqa: F811
    extra = [] if backbone == "scratch" else ["model.backbone.kind=pretrained", f"model.backbone.lm={lm_dirs['gpt2']}"]
    cfg = metadt_cfg(tmp_path, "train.steps=3", "train.lr=1e-2", *extra)
    run, live = loop.fit(cfg, progress=False)
    live.eval()
    reloaded, saved_cfg, info = load_run(run)
    sampler, _ = loop.make_sampler(saved_cfg)
    sampler.set_world(reloaded.world)
    batch = sampler.sample_torch()
    fresh = loop.build_model(saved_cfg, info).eval()
    with torch.no_grad():
        a, b, c = live(batch), reloaded(batch), fresh(batch)
        za, zb = live.contexts(batch), reloaded.contexts(batch)
    torch.testing.assert_close(b["action"], a["action"], rtol=0, atol=0)
    torch.testing.assert_close(zb, za, rtol=0, atol=0)
    assert not torch.equal(a["action"], c["action"]), "training changed nothing: the test could not fail"
    assert not torch.equal(za, fresh.contexts(batch)), "the world model did not train"


def test_resume_continues_both_stages_exactly(tmp_path, toy_store):  # noqa: F811
    full = loop.train(metadt_cfg(tmp_path, "name=full", "train.steps=4"), progress=False)
    part = loop.train(metadt_cfg(tmp_path, "name=part", "train.steps=2"), progress=False)
    loop.train(loop.resume_config(part, ["train.steps=4"]), resume=True, progress=False)

    def losses(run):
        recs = _records(run)
        return [r["loss"] for r in recs if "loss" in r], [r["wm_loss"] for r in recs if "wm_loss" in r]

    assert losses(part) == losses(full)
    assert sum("stage_train_s" in r for r in _records(part)) == 1


def test_world_model_stage_resumes_from_its_checkpoint(tmp_path, toy_store):  # noqa: F811
    """A run stopped inside the world-model stage continues it (same losses as uninterrupted)."""
    full = loop.train(metadt_cfg(tmp_path, "name=full"), progress=False)
    part_cfg = metadt_cfg(tmp_path, "name=part", "model.metadt.wm_steps=6")
    run = loop.Path(part_cfg.runs_dir) / "part"

    import lpdt.learners.stage as wmod  # the stage runner saves the world model's checkpoints

    real = wmod.save_checkpoint

    def stop_after_4(wm_dir, step, *a, **k):
        out = real(wm_dir, step, *a, **k)
        if step == 4:
            raise KeyboardInterrupt
        return out

    wmod.save_checkpoint = stop_after_4
    try:
        with pytest.raises(KeyboardInterrupt):
            loop.train(metadt_cfg(tmp_path, "name=part", "train.ckpt_every=2"), progress=False)
    finally:
        wmod.save_checkpoint = real
    assert find_checkpoint(run / "worldmodel").name == "step_00000004"
    loop.train(loop.resume_config(run), resume=True, progress=False)
    wm = [r["wm_loss"] for r in _records(run) if "wm_loss" in r]
    assert wm == [r["wm_loss"] for r in _records(full) if "wm_loss" in r]


def test_resume_refuses_a_changed_world_model_budget(tmp_path, toy_store):  # noqa: F811
    run = loop.train(metadt_cfg(tmp_path, "train.steps=2"), progress=False)
    with pytest.raises(ConfigError, match="model.metadt.wm_steps=6"):
        loop.train(loop.resume_config(run, ["train.steps=4", "model.metadt.wm_steps=8"]), resume=True,
                   progress=False)
