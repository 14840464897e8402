"""The vectorised stratified bootstrap against rliable's own estimates, on the same random stream.

rliable's ``StratifiedBootstrap`` draws from numpy's global RNG (it ignores ``random_state``), so
seeding that global RNG with ``np.random.seed(seed)`` right before each rliable call gives the
stream :mod:`lpdt.report.bootstrap` draws from ``RandomState(seed)``: estimates must then agree.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from lpdt.report import bootstrap as B

rliable = pytest.importorskip("rliable")
from rliable import library, metrics  # noqa: E402

REPS = 300


def _rliable(data, func, seed: int):
    np.random.seed(seed)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pt, ci = library.get_interval_estimates({"x": data}, func, reps=REPS,
                                                random_state=np.random.RandomState(seed))
    return np.asarray(pt["x"]), np.asarray(ci["x"])


@pytest.fixture
def scores() -> np.ndarray:
    return np.random.RandomState(7).normal(50.0, 20.0, size=(3, 5))  # [runs, tasks]


@pytest.mark.parametrize("seed", [0, 11])
def test_iqm_and_mean_equal_rliables(scores: np.ndarray, seed: int) -> None:
    want_pt, want_ci = _rliable(scores, lambda x: np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x)]),
                                seed)
    got = B.estimate(scores, {"iqm": B.iqm, "mean": B.mean}, REPS, seed)
    assert np.allclose([got["iqm"][0], got["mean"][0]], want_pt, rtol=0, atol=1e-9)
    assert np.allclose(got["iqm"][1], want_ci[:, 0], rtol=0, atol=1e-9)
    assert np.allclose(got["mean"][1], want_ci[:, 1], rtol=0, atol=1e-9)
    assert got["iqm"][1][0] < got["iqm"][1][1]  # a real interval, not a point


def test_profiles_and_their_bands_equal_rliables(scores: np.ndarray) -> None:
    tau = np.linspace(0.0, 100.0, 21)
    want_pt, want_ci = _rliable(scores, lambda s: library.score_distributions(s, tau), 3)
    pt, ci = B.estimate(scores, {"p": lambda s: B.profile(s, tau)}, REPS, 3)["p"]
    assert np.allclose(pt, want_pt) and np.allclose(ci, want_ci)
    assert np.any(ci[0] < ci[1])


@pytest.mark.parametrize("ny", [3, 2])  # equal and unequal run counts
def test_probability_of_improvement_equals_rliables(scores: np.ndarray, ny: int) -> None:
    y = np.random.RandomState(8).normal(45.0, 20.0, size=(ny, 5))
    y[0, 2] = scores[1, 2]  # a tie, which counts 1/2
    np.random.seed(5)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pt, ci = library.get_interval_estimates(
            {"x": [scores, y]}, lambda a, b: np.array([metrics.probability_of_improvement(a, b)]), reps=REPS,
            random_state=np.random.RandomState(5))
    got_pt, got_ci = B.estimate_poi(scores, y, REPS, 5)
    assert got_pt == pytest.approx(float(np.asarray(pt["x"]).ravel()[0]), abs=1e-12)
    assert np.allclose(got_ci, np.asarray(ci["x"]).ravel(), atol=1e-12)


def test_statistics_on_known_inputs() -> None:
    s = np.array([[1.0, 2.0], [3.0, 4.0], [5.0, 60.0]])  # 6 scores: IQM drops 1 and 60 -> mean(2, 3, 4, 5)
    assert B.iqm(s) == 3.5 and B.mean(s) == pytest.approx((3.0 + 22.0) / 2)
    assert B.profile(s, np.array([0.0, 3.0, 100.0])).tolist() == [1.0, 0.5, 0.0]
    x, y = np.array([[1.0], [3.0]]), np.array([[2.0], [3.0]])  # pairs: 1<2, 1<3, 3>2, 3=3 -> (1 + 0.5) / 4
    assert B.probability_of_improvement(x, y) == pytest.approx(0.375)
    assert B.probability_of_improvement(s, s) == pytest.approx(0.5)


def test_resampling_is_stratified_by_task_and_reproducible() -> None:
    x = np.array([[0.0, 10.0], [1.0, 11.0], [2.0, 12.0]])
    r = B.stratified_resample(x, 50, np.random.RandomState(0))
    assert r.shape == (50, 3, 2)
    assert set(np.unique(r[..., 0])) <= {0.0, 1.0, 2.0} and set(np.unique(r[..., 1])) <= {10.0, 11.0, 12.0}
    # each entry is its own draw: rows of one resample mix runs across tasks
    assert np.any(r[..., 1] - r[..., 0] != 10.0)
    assert np.array_equal(r, B.stratified_resample(x, 50, np.random.RandomState(0)))
    a = B.estimate(x, {"m": B.mean}, 200, 1)["m"][1]
    np.random.seed(99)  # the global RNG (which rliable would use) does not matter
    assert np.array_equal(a, B.estimate(x, {"m": B.mean}, 200, 1)["m"][1])


def test_bad_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match="n_runs"):
        B.stratified_resample(np.zeros(3), 10, np.random.RandomState(0))
    with pytest.raises(ValueError, match="same tasks"):
        B.paired_resamples(np.zeros((2, 3)), np.zeros((2, 4)), 10, np.random.RandomState(0))
