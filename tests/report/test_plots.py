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
    assert f"plot: {out / 'ratio_point_robot_expert.png'}" in text
