"""Return against training budget: the table and curves from the full evaluations of a run's checkpoints."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from lpdt.report.budget import budget_curve, budget_table, eval_labels, run_points
from lpdt.report.cells import build_cells
from lpdt.report.load import load_runs
from tests.report.helpers import LPDT_CLS, make_run


def _step_eval(run: Path, step: int, mean: float) -> None:
    (run / "eval" / f"{step}.json").write_text(json.dumps({"mean": mean, "checkpoint": str(step), "step": step}))


def _cells(tmp_path: Path):
    # Prompt-DT: 10 at step 2000, 20 at 5000, final -8 + 1 - s (its own eval, at train.steps 50,000)
    for s in range(3):
        r = make_run(tmp_path, f"pdt_{s}", {"45": -8.0 - s + 1}, seed=s)
        _step_eval(r, 2000, 10.0 + s)
        _step_eval(r, 5000, 20.0)
        (r / "eval" / "last_target1500.json").write_text(json.dumps({"mean": 99.0}))  # not a step: ignored
        l_ = make_run(tmp_path, f"lpdt_{s}", {"45": -6.0}, *LPDT_CLS, seed=s)
        _step_eval(l_, 2000, 30.0)
        if s < 2:
            _step_eval(l_, 5000, 40.0)  # one seed's 5000 is missing: shown over the two that have it
    make_run(tmp_path, "flat", {"45": -1.0}, "train.ratio=0.5")  # no step evaluations: no curve
    return {c.label + f"@{c.ratio:g}": c for c in build_cells(load_runs([tmp_path]).runs, reps=200)}


def test_run_points_are_its_step_evaluations_and_its_own_at_its_last_step(tmp_path: Path) -> None:
    r = make_run(tmp_path, "r", {"45": -3.0})
    _step_eval(r, 2000, 1.5)
    (r / "eval" / "2500.json").write_text("{torn")
    assert run_points(r, {"mean": -3.0}, 4000) == {2000: 1.5, 4000: -3.0}
    assert run_points(r, {"mean": -3.0, "step": 3000}, 4000) == {2000: 1.5, 3000: -3.0}


def test_budget_curve_is_mean_std_and_ci_over_seeds_per_step(tmp_path: Path) -> None:
    cells = _cells(tmp_path)
    v = budget_curve(cells["prompt-dt@1"])
    assert v["step"] == [2000, 5000, 50000] and v["n"] == [3, 3, 3]
    assert v["mean"] == pytest.approx([11.0, 20.0, -8.0]) and v["std"][0] == pytest.approx((2 / 3) ** 0.5)
    assert v["lo"][0] <= 11.0 <= v["hi"][0] and v["lo"][1] == v["hi"][1] == 20.0
    w = budget_curve(cells["lpdt-classifier@1"])
    assert w["n"] == [3, 2, 3] and w["mean"][1] == 40.0
    assert budget_curve(cells["prompt-dt@0.5"]) is None


def test_budget_table_has_a_column_per_step_and_marks_the_best_per_family_and_setting(tmp_path: Path) -> None:
    t = budget_table(list(_cells(tmp_path).values()), reps=200)
    assert t.header == ["method", "family", "data, ratio", "step 2,000", "step 5,000", "step 50,000"]
    rows = {r[0].text: r for r in t.rows}
    assert set(rows) == {"prompt-dt", "lpdt-classifier"}  # the cell without step evaluations has no row
    assert rows["lpdt-classifier"][3].mean == 30.0 and rows["lpdt-classifier"][3].mark == "best"
    assert rows["prompt-dt"][3].mark == "second" and rows["lpdt-classifier"][4].few  # 2 seeds at step 5,000
    assert budget_table([]) is None


def test_a_labelled_evaluation_of_the_same_checkpoints_is_its_own_table(tmp_path: Path) -> None:
    cells = _cells(tmp_path)
    assert eval_labels(list(cells.values())) == []  # last_target1500.json alone is no step evaluation
    for s, r in enumerate(sorted(tmp_path.glob("pdt_*"))):
        (r / "eval" / "2000_target1500.json").write_text(json.dumps({"mean": 50.0 + s}))
        (r / "eval" / "5000_other.json").write_text(json.dumps({"mean": -1.0}))
    r0 = sorted(tmp_path.glob("pdt_*"))[0]
    assert run_points(r0, {"mean": -7.0}, 50000, "target1500") == {2000: 50.0, 50000: 99.0}
    assert run_points(r0, {"mean": -7.0}, 50000) == {2000: 10.0, 5000: 20.0, 50000: -7.0}  # unlabelled as before
    assert run_points(r0, {"mean": -7.0}, 50000, "other") == {5000: -1.0}  # no last_other.json: no last point
    assert eval_labels(list(cells.values())) == ["other", "target1500"]
    v = budget_curve(cells["prompt-dt@1"], label="target1500")
    assert v["step"] == [2000, 50000] and v["mean"] == pytest.approx([51.0, 99.0])
    assert budget_curve(cells["lpdt-classifier@1"], label="target1500") is None
    t = budget_table(list(cells.values()), reps=200, label="target1500")
    assert "eval.label=target1500" in t.title and [r[0].text for r in t.rows] == ["prompt-dt"]
    assert t.header[3:] == ["step 2,000", "step 50,000"] and t.rows[0][3].mean == pytest.approx(51.0)


def test_each_method_keeps_its_colour_in_every_plot() -> None:
    from lpdt.report.plots import method_colour

    assert method_colour("csro") != method_colour("corro")
    assert method_colour("prompt-dt") == method_colour("prompt-dt (train.lr=0.001)")
    assert method_colour("my-method") == method_colour("my-method")
    from lpdt.report.plots import method_style

    corro, csro = method_style("corro"), method_style("csro")  # coinciding lines stay apart by marker and dash
    assert corro["marker"] != csro["marker"] and corro["linestyle"] != csro["linestyle"]
    assert method_style("prompt-dt") == method_style("prompt-dt (train.lr=0.001)")


CSRO_OWN = ["model.backbone.kind=scratch", "model.variant=csro", "model.reg=none", "eval.csro_context=own"]


def test_a_methods_own_file_suffix_is_not_read_as_an_eval_label(tmp_path: Path) -> None:
    # CSRO evaluated from its own online episodes names its files <checkpoint>_own[_<label>] (its learner's
    # result_label): "own" is no eval.label, and 2000.json (the demonstrations' context) is not this run's curve
    r = make_run(tmp_path, "csro_0", {"45": -1.0}, *CSRO_OWN)
    for stem, mean in {"2000_own": 1.0, "2000": 5.0, "2000_own_target1500": 2.0, "last_own_target1500": 3.0,
                       "last_target1500": 9.0}.items():
        (r / "eval" / f"{stem}.json").write_text(json.dumps({"mean": mean}))
    cells = build_cells(load_runs([tmp_path]).runs, reps=200)
    cfg = cells[0].runs[0].cfg
    assert run_points(r, {"mean": -1.0}, 4000, cfg=cfg) == {2000: 1.0, 4000: -1.0}
    assert run_points(r, {"mean": -1.0}, 4000, "target1500", cfg) == {2000: 2.0, 4000: 3.0}
    assert run_points(r, {"mean": -1.0}, 4000) == {2000: 5.0, 4000: -1.0}  # without the config: the plain names
    assert eval_labels(cells) == ["target1500"]
    (r / "eval" / "2000_own_target1500.json").unlink()
    assert eval_labels(cells) == []
