"""Report statistics on known inputs: task means, std, percentile bootstrap, IQM, normalisation."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats as sps

from lpdt.errors import ConfigError
from lpdt.report.stats import bootstrap_ci, iqm, mean_std, normalize_tasks, task_means


def test_task_means_average_eval_seeds_per_task() -> None:
    seeds = [{"per_task": {45: 1.0, 46: 3.0}}, {"per_task": {"45": 3.0, "46": 5.0}}]
    assert task_means(seeds) == {"45": 2.0, "46": 4.0}
    with pytest.raises(ValueError, match="different tasks"):
        task_means([{"per_task": {"45": 1.0}}, {"per_task": {"46": 1.0}}])


def test_mean_std_is_population_std() -> None:
    m, s = mean_std([-10.0, -12.0, -14.0])
    assert m == -12.0 and s == pytest.approx(np.sqrt(8 / 3))


def test_bootstrap_ci_of_two_values_is_their_range() -> None:
    # resampled means of (0, 10) are 0, 5, 10 with probabilities 1/4, 1/2, 1/4: the 2.5 % and 97.5 %
    # quantiles are exactly 0 and 10
    assert bootstrap_ci([0.0, 10.0], reps=4000, seed=3) == (0.0, 10.0)
    # at level 0.4 the quantiles 30 % and 70 % fall inside the mass at 5
    assert bootstrap_ci([0.0, 10.0], reps=4000, seed=3, level=0.4) == (5.0, 5.0)


def test_bootstrap_ci_matches_the_numpy_reference_and_scipy() -> None:
    x = np.array([3.0, -1.0, 4.0, 1.0, 5.0, 9.0, 2.0, 6.0])
    rng = np.random.default_rng(11)
    means = x[rng.integers(0, 8, size=(3000, 8))].mean(axis=1)
    assert bootstrap_ci(x, reps=3000, seed=11) == tuple(np.quantile(means, [0.025, 0.975]))
    ref = sps.bootstrap((x,), np.mean, n_resamples=20000, method="percentile", random_state=0).confidence_interval
    lo, hi = bootstrap_ci(x, reps=20000, seed=0)
    assert lo == pytest.approx(ref.low, abs=0.1) and hi == pytest.approx(ref.high, abs=0.1)


def test_bootstrap_ci_is_fixed_by_its_seed_and_degenerate_for_one_value() -> None:
    x = [1.0, 2.0, 7.0]
    assert bootstrap_ci(x, reps=500, seed=1) == bootstrap_ci(x, reps=500, seed=1)
    assert bootstrap_ci(x, reps=500, seed=1) != bootstrap_ci(x, reps=500, seed=2)
    assert bootstrap_ci([4.5], reps=100) == (4.5, 4.5)
    with pytest.raises(ConfigError, match="resamples"):
        bootstrap_ci(x, reps=0)


def test_iqm_on_known_arrays() -> None:
    assert iqm(np.arange(8.0)) == 3.5  # drops 0, 1 and 6, 7: mean of 2..5
    assert iqm([1.0, 2.0, 3.0, 4.0, 100.0]) == 3.0  # drops one value at each end
    assert iqm(np.array([[0.0, 1.0], [2.0, 3.0], [4.0, 5.0], [6.0, 7.0]])) == 3.5  # over all entries


def test_normalize_tasks_maps_random_to_0_and_expert_to_100() -> None:
    r = {"random": {"45": -20.0, "46": -10.0}, "expert": {"45": -5.0, "46": 0.0}}
    got, why = normalize_tasks({"45": -12.5, "46": -5.0}, r)
    assert got == {"45": 50.0, "46": 50.0} and why == ""
    assert normalize_tasks({"45": -20.0, "46": 0.0}, r)[0] == {"45": 0.0, "46": 100.0}
    got, why = normalize_tasks({"45": 1.0}, None)
    assert got is None and "no reference returns" in why
    got, why = normalize_tasks({"47": 1.0}, r)
    assert got is None and "task(s) 47" in why
    got, why = normalize_tasks({"45": 1.0}, {"random": {"45": 2.0}, "expert": {"45": 2.0}})
    assert got is None and why.startswith("task 45:") and "undefined" in why
