"""Statistics of a report: per-run task means, per-cell mean ± std and bootstrap CIs, normalised scores.

Conventions (said once here and in every report's notes):

- a run's return on a test task is the mean over its evaluation seeds of the per-seed mean over
  evaluation episodes; its score is the mean over test tasks;
- a *cell* is a set of runs that are equal but for the training seed; its ``std`` is the population
  standard deviation (``ddof=0``, as the per-run std of ``lpdt eval``) of the run scores, and its 95 %
  confidence interval is a percentile bootstrap of the mean over training seeds
  (:func:`bootstrap_ci`, fixed RNG seed, ``reps`` resamples);
- a normalised score is ``100 * (return - random) / (expert - random)`` per task
  (:func:`lpdt.data.references.normalized_score`): 0 is a uniform random policy, 100 the expert data.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from lpdt.errors import ConfigError, DataError

MIN_SEEDS = 3
"""Cells with fewer training seeds than this are flagged in every table."""
DEFAULT_REPS = 2000
"""Bootstrap resamples of a report (``lpdt report --reps``)."""
DEFAULT_SEED = 0
"""RNG seed of every bootstrap of a report (``lpdt report --bootstrap-seed``)."""


def task_means(seeds: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    """Mean return per test task over evaluation seeds (each seed's ``per_task`` is already an episode mean).

    Tasks are keyed by their id as a string (JSON's key type). Every seed must cover the same tasks.
    """
    if not seeds:
        raise ValueError("an evaluation needs at least one seed")
    per_seed = [{str(k): float(v) for k, v in s["per_task"].items()} for s in seeds]
    keys = sorted(per_seed[0], key=_task_order)
    if any(sorted(p, key=_task_order) != keys for p in per_seed):
        raise ValueError(f"evaluation seeds cover different tasks: {[sorted(p) for p in per_seed]}")
    return {t: float(np.mean([p[t] for p in per_seed])) for t in keys}


def _task_order(task: str) -> tuple[int, str]:
    """Numeric task ids in numeric order (then any other key)."""
    return (int(task), "") if task.lstrip("-").isdigit() else (2**62, task)


def mean_std(values: Sequence[float]) -> tuple[float, float]:
    """Mean and population std (``ddof=0``) of a non-empty sequence."""
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        raise ValueError("mean_std of no values")
    return float(a.mean()), float(a.std())


def bootstrap_ci(
    values: Sequence[float], reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED, level: float = 0.95
) -> tuple[float, float]:
    """Percentile bootstrap CI of the mean of ``values``.

    ``reps`` resamples of ``len(values)`` draws with replacement (``numpy.random.default_rng(seed)``,
    one ``integers(0, n, (reps, n))`` call), the mean of each, and the ``(1-level)/2`` and
    ``(1+level)/2`` quantiles of those means (numpy's default linear interpolation). One value
    gives the degenerate interval ``(v, v)``.
    """
    if reps < 1:
        raise ConfigError(f"bootstrap resamples must be >= 1, got {reps}")
    if not 0 < level < 1:
        raise ConfigError(f"confidence level must be in (0, 1), got {level}")
    a = np.asarray(values, dtype=np.float64)
    if a.size == 0:
        raise ValueError("bootstrap_ci of no values")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, a.size, size=(reps, a.size))  # [reps, n]
    means = a[idx].mean(axis=1)  # [reps]
    lo, hi = np.quantile(means, [(1 - level) / 2, (1 + level) / 2])
    return float(lo), float(hi)


def iqm(values: Sequence[float] | np.ndarray) -> float:
    """Interquartile mean: the mean of the middle 50 % (``scipy.stats.trim_mean(x, 0.25)`` over all entries)."""
    from scipy.stats import trim_mean

    a = np.asarray(values, dtype=np.float64).ravel()
    if a.size == 0:
        raise ValueError("iqm of no values")
    return float(trim_mean(a, 0.25))


def normalize_tasks(
    per_task: Mapping[str, float], references: Mapping[str, Mapping[str, float]] | None
) -> tuple[dict[str, float] | None, str]:
    """Normalised score per task from an eval file's ``references``; ``(None, why)`` when it cannot be done.

    ``references`` is ``{"random": {task: float}, "expert": {task: float}}``; every task of
    ``per_task`` must be in both. A task whose expert and random references are equal has no
    normalised score, and neither then has the run (the reason says which task).
    """
    from lpdt.data.references import normalized_score

    if not references:
        return None, "no reference returns in its eval file (re-evaluate it with this version of `lpdt eval`)"
    rnd, exp = references.get("random") or {}, references.get("expert") or {}
    missing = [t for t in per_task if str(t) not in rnd or str(t) not in exp]
    if missing:
        return None, f"no reference returns for task(s) {', '.join(map(str, missing))}"
    out = {}
    for t, r in per_task.items():
        try:
            out[str(t)] = normalized_score(r, float(rnd[str(t)]), float(exp[str(t)]))
        except (DataError, TypeError, ValueError) as e:
            return None, f"task {t}: {e}"
    return out, ""
