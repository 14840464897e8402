"""rliable aggregates on hand-made normalised scores: IQM, mean, probability of improvement, profiles."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lpdt.report.aggregate import aggregate, score_matrix
from lpdt.report.build import build_report, render
from lpdt.report.cells import build_cells
from lpdt.report.load import load_runs
from tests.report.helpers import LPDT_CLS, make_run, refs

R = refs({"45": 0.0}, {"45": 100.0})  # normalised score = return


def _runs(tmp: Path) -> None:
    # normalised scores (= returns): prompt-dt point_robot [2, 4], cheetah_vel [10, 12];
    # lpdt point_robot [3, 5], cheetah_vel [30, 40]
    for s, (a, b, c, d) in enumerate([(2.0, 10.0, 3.0, 30.0), (4.0, 12.0, 5.0, 40.0)]):
        make_run(tmp, f"pdt_pr{s}", {"45": a}, seed=s, references=R)
        make_run(tmp, f"pdt_cv{s}", {"45": b}, "family=cheetah_vel", seed=s, references=R)
        make_run(tmp, f"lpdt_pr{s}", {"45": c}, *LPDT_CLS, seed=s, references=R)
        make_run(tmp, f"lpdt_cv{s}", {"45": d}, "family=cheetah_vel", *LPDT_CLS, seed=s, references=R)


def test_iqm_mean_and_probability_of_improvement(tmp_path: Path) -> None:
    _runs(tmp_path)
    cells = build_cells(load_runs([tmp_path]).runs, reps=50)
    agg = aggregate(cells, reps=300, seed=0)
    assert agg.baseline == {"expert data, ratio 1": "prompt-dt"}
    rows = {r.method: r for r in agg.rows}
    pdt, lpdt = rows["prompt-dt"], rows["lpdt-classifier"]
    assert pdt.families == ["cheetah_vel", "point_robot"] and pdt.n_runs == 2
    # IQM of {2, 4, 10, 12}: the middle two, 4 and 10; of {3, 5, 30, 40}: 5 and 30
    assert pdt.iqm == 7.0 and lpdt.iqm == 17.5
    assert pdt.mean == 7.0 and lpdt.mean == 19.5
    for r in (pdt, lpdt):
        assert r.iqm_ci[0] <= r.iqm <= r.iqm_ci[1] and r.mean_ci[0] <= r.mean <= r.mean_ci[1]
    # P(lpdt > pdt): point_robot pairs (3>2, 3<4, 5>2, 5>4) = 3/4; cheetah_vel 4/4; mean 7/8
    assert lpdt.poi == 0.875 and pdt.poi is None
    assert lpdt.poi_families == ["cheetah_vel", "point_robot"]
    assert lpdt.poi_ci is not None and lpdt.poi_ci[0] <= 0.875 <= lpdt.poi_ci[1] <= 1.0
    again = aggregate(cells, reps=300, seed=0)
    assert [r.iqm_ci for r in again.rows] == [r.iqm_ci for r in agg.rows]  # fixed RNG seed


def test_performance_profiles(tmp_path: Path) -> None:
    _runs(tmp_path)
    agg = aggregate(build_cells(load_runs([tmp_path]).runs, reps=50), reps=200)
    prof = agg.profiles["expert data, ratio 1"]
    tau = np.array(prof["tau"])
    assert tau[0] == 0.0 and tau[-1] == 100.0
    pdt = np.array(prof["methods"]["prompt-dt"]["profile"])
    # share of the 4 prompt-dt scores {2, 4, 10, 12} above each tau
    assert np.allclose(pdt, [np.mean(np.array([2, 4, 10, 12]) > t) for t in tau])
    lo = np.array(prof["methods"]["prompt-dt"]["ci_low"])
    assert np.all(lo <= pdt + 1e-12)


def test_score_matrix_cuts_unequal_seed_counts_with_a_note(tmp_path: Path) -> None:
    for s in range(3):
        make_run(tmp_path, f"pr{s}", {"45": float(s)}, seed=s, references=R)
    make_run(tmp_path, "cv0", {"45": 9.0}, "family=cheetah_vel", seed=0, references=R)
    cells = build_cells(load_runs([tmp_path]).runs, reps=10)
    notes: list[str] = []
    mat, fams = score_matrix(cells, notes)
    assert mat.tolist() == [[9.0, 0.0]] and fams == ["cheetah_vel", "point_robot"]
    assert "3 seeds cut to 1" in notes[0]


def test_report_says_why_a_cell_is_not_aggregated(tmp_path: Path) -> None:
    _runs(tmp_path)
    make_run(tmp_path, "bare", {"45": 1.0}, "train.ratio=0.5", seed=0)
    rep = build_report([tmp_path], reps=100)
    text = render(rep, "markdown", "agg")
    assert "**Aggregates over families and seeds (rliable)**" in text
    assert "| lpdt-classifier | expert data, ratio 1 | 2 / 2 | 17.50 [" in text
    assert "prompt-dt on point_robot (expert data, ratio 0.5) is not in the aggregates" in text
    assert pytest.approx(0.875) == next(r.poi for r in rep.agg.rows if r.method == "lpdt-classifier")


def test_every_interval_is_rliables_on_the_same_stream(tmp_path: Path) -> None:
    """Each row's IQM, mean and P(improvement) intervals and each profile band equal rliable's own
    ``get_interval_estimates`` on the row's score matrix (global RNG seeded as rliable reads it)."""
    import warnings

    library = pytest.importorskip("rliable.library")
    from rliable import metrics

    _runs(tmp_path)
    make_run(tmp_path, "pdt_pr2", {"45": 7.0}, seed=2, references=R)
    make_run(tmp_path, "pdt_cv2", {"45": 8.0}, "family=cheetah_vel", seed=2, references=R)  # prompt-dt: 3 runs
    cells = build_cells(load_runs([tmp_path]).runs, reps=50)
    agg = aggregate(cells, reps=400, seed=3)
    mats = {c.label: score_matrix([d for d in cells if d.label == c.label])[0] for c in cells}

    def want(data, func):
        np.random.seed(3)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            _, ci = library.get_interval_estimates({"k": data}, func, reps=400, random_state=np.random.RandomState(3))
        return np.asarray(ci["k"])

    for r in agg.rows:
        ci = want(mats[r.method], lambda x: np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x)]))
        assert np.allclose(r.iqm_ci, ci[:, 0]) and np.allclose(r.mean_ci, ci[:, 1])
    pdt = next(r for r in agg.rows if r.method == "prompt-dt")
    assert pdt.iqm_ci != pdt.mean_ci  # 6 scores: the IQM trims, so its interval is its own
    lpdt = next(r for r in agg.rows if r.method == "lpdt-classifier")
    ci = want([mats["lpdt-classifier"], mats["prompt-dt"]],
              lambda a, b: np.array([metrics.probability_of_improvement(a, b)]))
    assert np.allclose(lpdt.poi_ci, ci.ravel())
    prof = agg.profiles["expert data, ratio 1"]
    tau = np.array(prof["tau"])
    for m, p in prof["methods"].items():
        ci = want(mats[m], lambda s: library.score_distributions(s, tau))
        assert np.allclose(p["ci_low"], ci[0]) and np.allclose(p["ci_high"], ci[1])
