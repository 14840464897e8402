"""Stratified bootstrap of score matrices, vectorised: rliable's estimates at a fraction of the cost.

rliable (Agarwal et al., 2021) computes an interval estimate by looping ``reps`` times in Python over
``arch``'s bootstrap, calling the statistic once per resample: for the Cheetah study's 57 runs a report
spent ~60 s there, 98 % of it in that loop (28 interval estimates, 16,016 Mann-Whitney tests, 20,020
profile evaluations). Here the resample *indices* are drawn once per estimate, the resampled scores
are one array ``[reps, n_runs, n_tasks]``, and every statistic (IQM, mean, performance profile,
probability of improvement) is computed on that whole array in a few numpy calls.

The draws are rliable's: per resample, ``choice(n_runs, (n_runs, n_tasks))`` -- each (run, task) entry
is an independent draw of a run *within that task* (stratified by task) -- and for two samples (the
probability of improvement) first the X draws then the Y draws. Intervals are arch's ``percentile``
method (``np.percentile`` of the resampled statistics). ``tests/report/test_bootstrap.py`` checks that
these estimates equal rliable's ``get_interval_estimates`` given the same random stream.

One difference on purpose: rliable's ``StratifiedBootstrap`` draws from numpy's *global* RNG and
ignores its ``random_state`` argument, so its intervals change from call to call; ours draw from
``numpy.random.RandomState(seed)`` and are reproducible (the stream rliable would use after
``np.random.seed(seed)``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

LEVEL = 0.95
"""Coverage of every interval (two-sided, percentile method)."""


def stratified_resample(x: np.ndarray, reps: int, rs: np.random.RandomState) -> np.ndarray:
    """``[reps, n_runs, n_tasks]``: ``reps`` resamples of the ``[n_runs, n_tasks]`` scores, runs drawn per task."""
    x = np.asarray(x, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < 1:
        raise ValueError(f"scores must be [n_runs >= 1, n_tasks], got shape {x.shape}")
    n, m = x.shape
    idx = rs.randint(0, n, size=(reps, n, m))  # [reps, n, m]: the run each entry takes, per task
    return x[idx, np.arange(m)]  # [reps, n, m]


def paired_resamples(x: np.ndarray, y: np.ndarray, reps: int,
                     rs: np.random.RandomState) -> tuple[np.ndarray, np.ndarray]:
    """Independent stratified resamples of two score matrices (same tasks), rliable's draw order."""
    x, y = np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)
    if x.ndim != 2 or y.ndim != 2 or x.shape[1] != y.shape[1]:
        raise ValueError(f"two score matrices over the same tasks needed, got shapes {x.shape} and {y.shape}")
    (nx, m), ny = x.shape, y.shape[0]
    ix = np.empty((reps, nx, m), dtype=np.int64)
    iy = np.empty((reps, ny, m), dtype=np.int64)
    for r in range(reps):  # index draws only (cheap): rliable's order, X then Y within each resample
        ix[r] = rs.randint(0, nx, size=(nx, m))
        iy[r] = rs.randint(0, ny, size=(ny, m))
    cols = np.arange(m)
    return x[ix, cols], y[iy, cols]  # [reps, nx, m], [reps, ny, m]


def iqm(s: np.ndarray) -> np.ndarray:
    """Interquartile mean over all runs × tasks of each ``[..., n, m]`` matrix (scipy's ``trim_mean(·, 0.25)``)."""
    flat = np.sort(s.reshape(*s.shape[:-2], -1), axis=-1)  # [..., n*m]
    cut = int(0.25 * flat.shape[-1])
    return flat[..., cut:flat.shape[-1] - cut].mean(axis=-1)


def mean(s: np.ndarray) -> np.ndarray:
    """Mean over tasks of the mean over runs (rliable's ``aggregate_mean``) of each ``[..., n, m]`` matrix."""
    return s.mean(axis=-2).mean(axis=-1)


def profile(s: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """``[..., len(tau)]``: the share of runs × tasks scoring above each τ (rliable's ``score_distributions``)."""
    flat = s.reshape(*s.shape[:-2], -1)  # [..., n*m]
    return (flat[..., None, :] > np.asarray(tau)[:, None]).mean(axis=-1)


def probability_of_improvement(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """P(X > Y) averaged over tasks for ``x [..., nx, m]``, ``y [..., ny, m]``.

    Per task, the Mann-Whitney U statistic of X over all ``nx · ny`` pairs, ties counting ½, divided by
    ``nx · ny`` -- rliable's ``probability_of_improvement`` (which also gives ½ to identical samples,
    as this formula does by symmetry).
    """
    d = x[..., :, None, :] - y[..., None, :, :]  # [..., nx, ny, m]
    p = (d > 0).mean(axis=(-3, -2)) + 0.5 * (d == 0).mean(axis=(-3, -2))  # [..., m]
    return p.mean(axis=-1)


def percentile_interval(samples: np.ndarray, level: float = LEVEL) -> np.ndarray:
    """``[2, ...]`` lower and upper percentile bounds of the resampled statistics ``samples [reps, ...]``."""
    a = (1.0 - level) / 2
    return np.percentile(samples, [100 * a, 100 * (1 - a)], axis=0)


def estimate(x: np.ndarray, stats: dict[str, Callable[[np.ndarray], np.ndarray]], reps: int, seed: int,
             level: float = LEVEL) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Point estimate and ``[2, ...]`` interval of each statistic of one score matrix, all on one resample set."""
    res = stratified_resample(x, reps, np.random.RandomState(seed))  # [reps, n, m]
    x = np.asarray(x, dtype=np.float64)
    return {k: (np.asarray(f(x)), percentile_interval(f(res), level)) for k, f in stats.items()}


def estimate_poi(x: np.ndarray, y: np.ndarray, reps: int, seed: int,
                 level: float = LEVEL) -> tuple[float, np.ndarray]:
    """P(X > Y) and its ``[2]`` interval, X and Y resampled independently (rliable's independent bootstrap)."""
    rx, ry = paired_resamples(x, y, reps, np.random.RandomState(seed))
    pt = float(probability_of_improvement(np.asarray(x, dtype=np.float64), np.asarray(y, dtype=np.float64)))
    return pt, percentile_interval(probability_of_improvement(rx, ry), level)
