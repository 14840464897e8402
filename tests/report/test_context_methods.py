"""The report names and counts the context-based methods (CORRO, CSRO) and the stored method names."""

from __future__ import annotations

from pathlib import Path

import pytest

from lpdt.report.build import build_report, render
from lpdt.report.cells import build_cells
from lpdt.report.compute import compute_rows, pretrain_seconds
from lpdt.report.load import load_runs
from lpdt.report.tables import compute_table, markdown
from tests.report.helpers import make_run

CORRO = ["model.backbone.kind=scratch", "model.variant=corro", "model.reg=none"]
PARAMS = {"trainable": 212_345, "total": 280_000, "transformer_trainable": 0, "transformer_total": 0,
          "encoder": 5_000, "actor": 70_000, "critics": 137_000}


def test_corro_cells_are_labelled_and_their_parameters_are_not_a_transformers(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    metrics = [{"step": 0, "stage": "cvae", "stage_step": 10, "stage_train_s": 4.0},
               {"step": 0, "stage": "encoder", "stage_step": 10, "stage_train_s": 6.0},
               {"step": 10, "loss": 1.0, "steps_per_s": 1.0}, {"step": 10, "eval_return": 5.0}]
    for s in (0, 1):
        make_run(runs, f"c{s}", {"45": 1.0 + s, "46": 2.0}, *CORRO, seed=s, metrics=metrics, params=PARAMS)
        make_run(runs, f"p{s}", {"45": 3.0, "46": 4.0 + s}, seed=s, params={**PARAMS, "transformer_trainable": 595_072,
                                                                          "transformer_total": 595_072})
    loaded = load_runs([runs])
    cells = build_cells(loaded.runs, reps=200)
    assert sorted(c.label for c in cells) == ["corro", "prompt-dt"]
    corro = next(c for c in cells if c.label == "corro")
    assert pretrain_seconds(corro.runs[0]) == 10.0  # both stages count toward the training time
    text = markdown([compute_table(compute_rows(cells))])
    assert "none (0.21M encoder + actor-critic)" in text and "0.60M" in text
    assert "| corro" in render(build_report([runs], reps=200, aggregates=False), which="1")


def test_a_stored_method_name_is_the_label_and_older_seeds_join_its_cell(tmp_path: Path) -> None:
    runs = tmp_path / "runs"
    make_run(runs, "a0", {"45": 1.0}, "method=my-prompt-dt", seed=0)
    make_run(runs, "a1", {"45": 2.0}, seed=1)  # a seed run before runs stored their method
    cells = build_cells(load_runs([runs]).runs, reps=200)
    assert [(c.label, c.n) for c in cells] == [("my-prompt-dt", 2)]


def _encoder_log(losses: list[float], every: int = 100) -> list[dict]:
    """CORRO's encoder stage records, one per ``every`` steps, with these contrastive losses."""
    return [{"step": 0, "stage": "encoder", "stage_step": every * (i + 1), "contrastive_loss": v}
            for i, v in enumerate(losses)]


def test_corro_caveat_reads_the_encoders_last_tenth_against_chance() -> None:
    """ln(1 + 16) = 2.833: a final loss within 2 % of it is at chance; the final loss is the mean over the last 10 %
    of the stage's steps (here the last 2 of 20 records), so one early or one lucky batch does not decide it."""
    import math

    from lpdt.config import make_config
    from lpdt.methods.context.config import corro_caveats, encoder_final_loss
    from lpdt.registry import run_caveats

    cfg = make_config(overrides=[*CORRO, "model.corro.encoder_steps=2000"])
    chance = math.log(17)
    stuck = _encoder_log([chance] * 18 + [2.80, 2.84])  # tail mean 2.82 > 0.98 * 2.833 = 2.776
    assert encoder_final_loss(stuck, 2000) == pytest.approx(2.82)
    [line] = corro_caveats(cfg, stuck)
    assert "at chance" in line and "2.820" in line and "2.833" in line and "encoder_steps" in line
    assert run_caveats(cfg, stuck) == [line]
    left = _encoder_log([chance] * 18 + [2.70, 2.74])  # tail mean 2.72 < 2.776: it left chance
    assert corro_caveats(cfg, left) == []
    assert corro_caveats(cfg, _encoder_log([chance] * 19 + [1.0])) == []  # tail mean 1.92
    assert corro_caveats(cfg, [{"step": 10, "loss": 1.0}]) == []  # no encoder records: nothing to say
    assert corro_caveats(make_config(overrides=[*CORRO, "model.corro.negatives_n=64"]), stuck) == []  # ln 65 = 4.17
    assert run_caveats(make_config(), stuck) == []  # Prompt-DT registers none


def test_report_marks_a_cell_whose_runs_have_caveats(tmp_path: Path) -> None:
    import math

    runs = tmp_path / "runs"
    for s in (0, 1, 2):
        losses = [math.log(17)] * 20 if s < 2 else [1.0] * 20
        make_run(runs, f"c{s}", {"45": 1.0 + s, "46": 2.0}, *CORRO, seed=s, metrics=_encoder_log(losses, 100),
                 params=PARAMS)
        make_run(runs, f"p{s}", {"45": 3.0, "46": 4.0 + s}, seed=s)
    rep = build_report([runs], reps=200, aggregates=False)
    corro = next(c for c in rep.cells if c.label == "corro")
    assert sorted(corro.caveats) == ["c0", "c1"] and corro.to_json()["caveats"]["c0"][0].startswith("CORRO's")
    text = render(rep, which="1")
    [row] = [line for line in text.splitlines() if line.startswith("| corro")]
    assert row.rstrip(" |").endswith("‡")
    assert "2 of 3 run(s) (c0, c1): CORRO's encoder ended at chance" in text
    [pdt] = [line for line in text.splitlines() if line.startswith("| prompt-dt")]
    assert "‡" not in pdt
    cells_text = render(rep, which="cells")
    assert "‡ corro on point_robot" in cells_text
