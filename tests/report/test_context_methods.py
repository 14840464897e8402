"""The report names and counts the context-based methods (CORRO, CSRO) and the stored method names."""

from __future__ import annotations

from pathlib import Path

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
