"""The compute table: parameters, training time to a target from metrics, inference time."""

from __future__ import annotations

from pathlib import Path

import pytest

from lpdt.errors import ConfigError
from lpdt.report.build import build_report, parse_targets, render
from lpdt.report.cells import build_cells
from lpdt.report.compute import compute_rows, fmt_duration, rollout_seconds, time_to_target
from lpdt.report.load import load_runs
from tests.report.helpers import LPDT_CLS, make_run

TRAIN = [{"step": 10, "loss": 1.0, "steps_per_s": 10.0}, {"step": 20, "loss": 0.9, "steps_per_s": 5.0},
         {"step": 30, "loss": 0.8, "steps_per_s": 10.0}]


def _run(tmp: Path, evals: list[tuple[int, float]], name: str = "r", *ov: str, seed: int = 0) -> Path:
    recs = TRAIN + [{"step": s, "eval_return": v, "eval_per_task": {"45": v}} for s, v in evals]
    return make_run(tmp, name, {"45": evals[-1][1] if evals else -7.0}, *ov, seed=seed, metrics=recs,
                    params={"transformer_trainable": 595072, "trainable": 600000, "device": "cuda:0 (H100)"},
                    rollout_s=[1.0, 2.0])


def test_time_to_target_sums_logging_windows(tmp_path: Path) -> None:
    (rec,) = load_runs([_run(tmp_path, [(20, -9.0), (30, -7.0)])]).runs
    assert time_to_target(rec, -8.0) == pytest.approx(10 / 10 + 10 / 5 + 10 / 10)  # reached at step 30
    assert time_to_target(rec, -9.0) == pytest.approx(3.0)  # step 20
    assert time_to_target(rec, 0.0) is None  # never reached
    (mid,) = load_runs([_run(tmp_path / "b", [(25, -1.0)])]).runs
    assert time_to_target(mid, -2.0) == pytest.approx(1 + 2 + 5 / 10)  # inside the third window
    (late,) = load_runs([_run(tmp_path / "c", [(40, -1.0)])]).runs
    assert time_to_target(late, -2.0) is None  # no throughput records up to step 40


def test_compute_rows_default_target_is_prompt_dts_score(tmp_path: Path) -> None:
    _run(tmp_path, [(20, -9.0), (30, -7.0)], "pdt")  # final -7 -> the family's default target
    _run(tmp_path, [(10, -6.0), (30, -5.0)], "lpdt", *LPDT_CLS)
    make_run(tmp_path, "old", {"45": -7.5}, "train.lr=0.5")  # no metrics, params or timing
    rows = {r.method: r for r in compute_rows(build_cells(load_runs([tmp_path]).runs, reps=10))}
    lp = rows["lpdt-classifier"]
    assert lp.target == -7.0 and lp.target_source == "Prompt-DT's final score"
    assert lp.train_s == pytest.approx(1.0) and lp.reached == 1 and lp.n == 1
    assert lp.transformer_trainable == 595072 and lp.inference_s == 1.5 and lp.train_device == "cuda:0 (H100)"
    old = next(r for m, r in rows.items() if "train.lr=0.5" in m)
    assert old.train_s is None and "no eval-during-training records" in old.train_note
    assert old.transformer_trainable is None and old.inference_s is None
    given = {r.method: r for r in compute_rows(build_cells(load_runs([tmp_path]).runs, reps=10),
                                                targets={"point_robot": -8.0})}
    assert given["lpdt-classifier"].target == -8.0 and given["lpdt-classifier"].target_source == "given"


def test_compute_table_text(tmp_path: Path) -> None:
    _run(tmp_path, [(20, -9.0), (30, -7.0)], "pdt")
    _run(tmp_path, [(20, -9.5)], "lpdt", *LPDT_CLS)
    md = render(build_report([tmp_path], reps=10), "markdown", "7")
    assert ("| prompt-dt | point_robot, expert data, ratio 1 | 0.60M | 4.0s (target -7.00, 1/1 seeds) | "
            "1.50s (1 tasks x 2 episodes) | cuda:0 (H100) / cpu |") in md
    assert "| lpdt-classifier | point_robot, expert data, ratio 1 | 0.60M | n/a: target not reached |" in md


def test_fmt_duration_and_targets() -> None:
    assert [fmt_duration(s) for s in (None, 41.23, 750.0, 13680.0)] == ["n/a", "41.2s", "12.5min", "3.8h"]
    assert parse_targets(["ant_dir=650", "point_robot=-8"]) == {"ant_dir": 650.0, "point_robot": -8.0}
    with pytest.raises(ConfigError, match="FAMILY=SCORE"):
        parse_targets(["ant_dir"])


def test_metadt_world_model_time_and_prompt_choice_count(tmp_path: Path) -> None:
    """Meta-DT: the world-model stage's seconds add to the training time, the test-time prompt choice to inference."""
    wm = [{"step": 0, "stage": "worldmodel", "wm_step": 50, "wm_loss": 0.1, "wm_steps_per_s": 25.0},
          {"step": 0, "stage": "worldmodel", "wm_step": 50, "wm_train_s": 2.0}]
    run = make_run(tmp_path, "md", {"45": -7.0}, metrics=wm + TRAIN + [{"step": 30, "eval_return": -7.0}],
                   rollout_s=[1.0, 2.0])
    (rec,) = load_runs([run]).runs
    assert time_to_target(rec, -8.0) == pytest.approx(2.0 + 4.0)  # world model, then the policy's 3 windows
    assert rollout_seconds(rec) == pytest.approx(1.5)
    rec.eval["timing"]["prompt_s"] = [0.5, 0.25]
    assert rollout_seconds(rec) == pytest.approx(1.5 + 0.375)
