"""PNG plots: learning curves with CI bands, return vs ratio, aggregates and profiles, as valid PNG files."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lpdt.cli import main
from lpdt.report.cells import build_cells
from lpdt.report.load import load_runs
from lpdt.report.plots import curve
from lpdt.report.stats import bootstrap_ci
from tests.report.helpers import LPDT_CLS, make_run, refs

PNG = b"\x89PNG\r\n\x1a\n"
R = refs({"45": -20.0}, {"45": 0.0})


def _runs(tmp: Path) -> None:
    for s in range(2):
        curve_recs = [{"step": 10, "eval_return": -12.0 + s}, {"step": 20, "eval_return": -9.0 - s}]
        make_run(tmp, f"pdt{s}", {"45": -9.0}, seed=s, references=R, metrics=curve_recs)
        make_run(tmp, f"lpdt{s}", {"45": -7.0}, *LPDT_CLS, seed=s, references=R)  # no curve
        make_run(tmp, f"pdt_tenth{s}", {"45": -11.0 + s}, "train.ratio=0.1", seed=s, references=R)


def test_curve_is_the_seed_mean_with_a_bootstrap_band(tmp_path: Path) -> None:
    _runs(tmp_path)
    cells = {(c.label, c.ratio): c for c in build_cells(load_runs([tmp_path]).runs, reps=50)}
    v = curve(cells[("prompt-dt", 1.0)], reps=400, seed=2)
    assert v is not None and v["step"] == [10, 20] and v["mean"] == [-11.5, -9.5] and v["n"] == [2, 2]
    assert (v["lo"][0], v["hi"][0]) == bootstrap_ci([-12.0, -11.0], reps=400, seed=2)
    assert curve(cells[("lpdt-classifier", 1.0)]) is None


def test_report_plots_are_valid_png_files(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import matplotlib.image as mpimg

    _runs(tmp_path / "runs")
    out = tmp_path / "plots"
    assert main(["report", "--runs-dir", str(tmp_path / "runs"), "--plots", str(out), "--reps", "100"]) == 0
    text = capsys.readouterr().out
    names = sorted(p.name for p in out.iterdir())
    assert names == ["aggregate_expert-data-ratio-0.1.png", "aggregate_expert-data-ratio-1.png",
                     "curve_point_robot_expert-data-ratio-1.png", "profile_expert-data-ratio-0.1.png",
                     "profile_expert-data-ratio-1.png", "ratio_point_robot_expert.png"]
    for p in out.iterdir():
        assert p.read_bytes()[:8] == PNG
        img = mpimg.imread(p)
        assert img.ndim == 3 and img.shape[0] > 100 and np.ptp(img) > 0  # something was drawn
    assert "no eval-during-training records for lpdt-classifier" in text
    assert "the bands of prompt-dt come from fewer than 3 training seeds at some steps" in text  # 2 seeds here
    assert f"plot: {out / 'ratio_point_robot_expert.png'}" in text


def test_budget_plots_draw_return_and_loss_against_steps(tmp_path: Path) -> None:
    import json

    from lpdt.report.plots import budget_plots

    for s in range(3):
        r = make_run(tmp_path / "runs", f"b{s}", {"45": -5.0 - s}, seed=s, references=R,
                     metrics=[{"step": k, "loss": 1.0 / k} for k in (1, 2, 3)])
        (r / "eval" / "2.json").write_text(json.dumps({"mean": -9.0}))
    cells = build_cells(load_runs([tmp_path / "runs"]).runs, reps=50)
    paths = budget_plots(cells, tmp_path / "plots", reps=50)
    assert sorted(p.name for p in paths) == ["budget_point_robot_expert-data-ratio-1.png",
                                             "loss_point_robot_expert-data-ratio-1.png"]
    assert all(p.read_bytes()[:8] == PNG for p in paths)


def test_an_empty_report_of_a_sweep_of_sweeps_folder_points_to_its_sweep(tmp_path: Path, monkeypatch) -> None:
    from lpdt.report.build import NothingToReport, build_report

    (tmp_path / "configs" / "sweeps").mkdir(parents=True)
    (tmp_path / "configs" / "sweeps" / "t1.yaml").write_text("name: t1-cpu\ninclude: [a.yaml]\n")
    (tmp_path / "results" / "t1-cpu").mkdir(parents=True)
    (tmp_path / "results" / "t1-cpu" / "report.md").write_text("tables\n")
    monkeypatch.chdir(tmp_path)
    with pytest.raises(NothingToReport, match=r"`lpdt report --sweep configs/sweeps/t1.yaml runs_dir=results`"):
        build_report(["results/t1-cpu"])
    (tmp_path / "other").mkdir()
    with pytest.raises(NothingToReport, match="evaluate runs with `lpdt eval RUN`"):
        build_report(["other"])
