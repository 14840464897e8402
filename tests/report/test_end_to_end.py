"""Train and evaluate two tiny Point-robot runs (seeds 0, 1), then report them through the CLI."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import lpdt.eval.evaluate as evaluate
import lpdt.methods.dt.learner as dtl
import lpdt.train.loop as loop
from lpdt.cli import main
from lpdt.config import make_config
from lpdt.data.references import normalized_score
from lpdt.errors import ConfigError
from lpdt.runs import load_run

TINY = ["train.steps=4", "train.batch_per_task=1", "train.warmup_steps=2", "train.log_every=2",
        "train.ckpt_every=2", "model.backbone.n_layer=1", "model.backbone.hidden=24", "model.backbone.n_head=3",
        "model.context_len=4", "model.prompt_len=2", "device=cpu", "train.eval_every=2", "eval.curve_episodes=1",
        "eval.episodes=2", "eval.seeds=[0,1]"]  # the runs' own evaluation: what ecfg below asks
REFS = {"random": {str(t): -20.0 for t in range(45, 50)}, "expert": {str(t): -5.0 for t in range(45, 50)}}


@pytest.mark.slow
def test_train_eval_report_two_seeds(tmp_path: Path, fake_data, monkeypatch: pytest.MonkeyPatch,  # noqa: ANN001
                                     capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setattr(evaluate, "load_prompts", fake_data.load_prompts)
    runs = tmp_path / "runs"
    ecfg = make_config(overrides=["eval.episodes=2", "eval.seeds=[0,1]"]).eval
    trained = []
    for seed in (0, 1):
        cfg = make_config(overrides=[f"runs_dir={runs}", f"data_dir={tmp_path}/data", f"name=pr-{'ab'[seed]}",
                                     f"train.seed={seed}", *TINY])
        trained.append(loop.train(cfg, progress=False))
        params = json.loads((trained[-1] / "params.json").read_text())
        model, _, _ = load_run(trained[-1])
        assert params == {**dtl.param_counts(model), "device": "cpu"}
    # without a manifest the references cannot be had: the eval file says so instead of failing
    res = evaluate.evaluate_run(trained[0], ecfg, device="cpu", save=False)
    assert res["references"] is None and "no manifest" in res["references_note"]

    asked = []

    def refs(data_dir, family, tasks):  # noqa: ANN001, ANN202
        asked.append((family.name, list(tasks)))
        return REFS

    monkeypatch.setattr(evaluate, "reference_returns", refs)
    results = [evaluate.evaluate_run(run, ecfg, device="cpu") for run in trained]
    assert asked == [("point_robot", [45, 46, 47, 48, 49])] * 2
    saved = json.loads((runs / "pr-a" / "eval" / "last.json").read_text())
    assert saved["references"] == REFS and saved["timing"]["batch"] == 10 and saved["timing"]["device"] == "cpu"
    assert len(saved["timing"]["rollout_s"]) == 2 and all(s["rollout_s"] > 0 for s in saved["seeds"])
    assert saved["timing"]["fast"] is True and not any("fast" in s for s in saved["seeds"])  # the KV-cached path ran
    # a second evaluation under a label (another target) keeps the first file
    other = make_config(overrides=["eval.episodes=2", "eval.seeds=[0,1]", "eval.target=-1", "eval.label=t-1"]).eval
    evaluate.evaluate_run(trained[0], other, device="cpu")
    assert json.loads((runs / "pr-a" / "eval" / "last.json").read_text()) == saved
    assert (runs / "pr-a" / "eval" / "last_t-1.json").is_file()
    with pytest.raises(ConfigError, match="eval.label"):
        make_config(overrides=["eval.label=a/b"])
    capsys.readouterr()

    assert main(["report", "--runs-dir", str(runs), "--json", "--reps", "200", "--plots", str(tmp_path / "p")]) == 0
    out, err = capsys.readouterr()
    assert err == ""
    rep = json.loads(out)
    (cell,) = rep["cells"]
    scores = [r["mean"] for r in results]
    assert cell["method"] == "prompt-dt" and cell["runs"] == ["pr-a", "pr-b"] and cell["train_seeds"] == [0, 1]
    assert cell["mean"] == pytest.approx(np.mean(scores)) and cell["std"] == pytest.approx(np.std(scores))
    assert cell["few_seeds"] and cell["ci95"][0] <= cell["mean"] <= cell["ci95"][1]
    norm = [np.mean([normalized_score(np.mean([s["per_task"][t] for s in r["seeds"]]), -20.0, -5.0)
                     for t in r["seeds"][0]["per_task"]]) for r in results]
    assert cell["normalized"]["scores"] == pytest.approx(norm)
    (row,) = rep["compute"]
    assert row["transformer_trainable"] == params["transformer_trainable"] and row["inference_s"] > 0
    # eval-during-training records at steps 2 and 4; the default target is this cell's own final score
    curves = [[(m["step"], m["eval_return"]) for m in loop.read_metrics(run / "metrics.jsonl") if "eval_return" in m]
              for run in trained]
    assert [[s for s, _ in c] for c in curves] == [[2, 4], [2, 4]]
    assert row["target"] == pytest.approx(cell["mean"]) and row["reached"] == sum(
        any(v >= cell["mean"] for _, v in c) for c in curves)
    assert (row["train_s"] is None) == (row["reached"] == 0) and row["train_note"] in ("", "target not reached")
    assert rep["aggregates"]["rows"][0]["method"] == "prompt-dt"
    assert sorted(p.name for p in (tmp_path / "p").iterdir()) == [
        "aggregate_expert-data-ratio-1.png", "curve_point_robot_expert-data-ratio-1.png",
        "profile_expert-data-ratio-1.png"]
    assert main(["report", "--runs-dir", str(runs), "--format", "latex", "--table", "1", "--reps", "50"]) == 0
    assert r"prompt-dt & \textbf{" in capsys.readouterr().out
