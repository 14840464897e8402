"""Aggregates across families and training seeds with ``rliable`` (Agarwal et al., 2021).

Per data setting (quality, ratio) and method: a score matrix of normalised scores, one column per
family (the run's mean normalised score over that family's test tasks) and one row per training
seed. From it, with rliable's stratified bootstrap (runs resampled within each family, fixed RNG
seed, ``reps`` resamples, percentile 95 % intervals; computed vectorised by :mod:`lpdt.report.bootstrap`,
equal to rliable's own estimates on the same random stream):

- IQM (25 % trimmed mean over all runs × families) and mean;
- probability of improvement of the method over Prompt-DT on the families both have
  (``P(X > Y)`` per family from the Mann-Whitney U statistic, averaged over families);
- performance profiles: the share of runs × families whose score exceeds τ, on a grid of τ (only
  when asked for: the plots and the JSON report show them, no table does).

A family where a method has more training seeds than in another is cut to the smallest count, its
lowest seeds kept (said in the notes): a stratified bootstrap needs one row count per method.
"""

from __future__ import annotations

from collections import defaultdict
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from lpdt.report import bootstrap as B
from lpdt.report.cells import Cell
from lpdt.report.stats import DEFAULT_REPS, DEFAULT_SEED

PROFILE_POINTS = 41
"""Thresholds τ of a performance profile."""


@dataclass
class Aggregate:
    """IQM, mean and probability of improvement of one method in one data setting."""

    setting: str
    method: str
    families: list[str]
    n_runs: int
    iqm: float
    iqm_ci: tuple[float, float]
    mean: float
    mean_ci: tuple[float, float]
    poi: float | None = None
    """P(method > Prompt-DT); None for Prompt-DT itself or without a common family."""
    poi_ci: tuple[float, float] | None = None
    poi_families: list[str] = field(default_factory=list)


@dataclass
class Aggregates:
    """Everything of the rliable analysis, by data setting."""

    rows: list[Aggregate]
    baseline: dict[str, str]
    """Setting -> the method taken as Prompt-DT."""
    profiles: dict[str, dict[str, Any]]
    """Setting -> ``{"tau": [...], "methods": {method: {"profile", "ci_low", "ci_high"}}}``."""
    notes: list[str]

    def to_json(self) -> dict[str, Any]:
        return {"rows": [asdict(r) for r in self.rows], "baseline": self.baseline, "profiles": self.profiles,
                "notes": self.notes}


def setting_name(quality: str, ratio: float) -> str:
    return f"{quality} data, ratio {ratio:g}"


def score_matrix(cells: Sequence[Cell], notes: list[str] | None = None) -> tuple[np.ndarray, list[str]]:
    """``[n_runs, n_families]`` normalised scores of one method's cells (one per family), and the families."""
    cells = sorted(cells, key=lambda c: c.family)
    n = min(len(c.norm_scores or []) for c in cells)
    cols = []
    for c in cells:
        order = np.argsort(c.seeds, kind="stable")[:n]
        if c.n > n and notes is not None:
            notes.append(f"{c.label} on {c.family}: {c.n} seeds cut to {n} (the fewest of its families) for the "
                         "aggregate")
        cols.append(np.asarray(c.norm_scores, dtype=np.float64)[order])
    return np.stack(cols, axis=1), [c.family for c in cells]  # [n_runs, n_families]


def aggregate(cells: Sequence[Cell], reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED,
              profiles: bool = True) -> Aggregates:
    """The aggregates of every data setting (cells without normalised scores are left out, with a note).

    ``profiles=False`` skips the performance profiles (``Aggregates.profiles`` is then empty).
    """
    notes: list[str] = []
    by: dict[str, dict[str, list[Cell]]] = defaultdict(lambda: defaultdict(list))
    for c in cells:
        if c.norm_scores is None:
            notes.append(f"{c.label} on {c.family} ({setting_name(c.quality, c.ratio)}) is not in the aggregates: "
                         f"{c.norm_note}")
            continue
        by[setting_name(c.quality, c.ratio)][c.label].append(c)
    rows: list[Aggregate] = []
    baselines: dict[str, str] = {}
    profs: dict[str, dict[str, Any]] = {}
    for setting, methods in by.items():
        mats = {m: score_matrix(cs, notes) for m, cs in sorted(methods.items())}
        fams = {m: f for m, (_, f) in mats.items()}
        if len({tuple(f) for f in fams.values()}) > 1:
            cover = "; ".join(f"{m}: {', '.join(f)}" for m, f in fams.items())
            notes.append(f"{setting}: methods cover different families ({cover}); compare their aggregates with care")
        base = _baseline(methods)
        if base:
            baselines[setting] = base
        else:
            notes.append(f"{setting}: no Prompt-DT cells (scratch backbone, DT variant): no probability of improvement")
        tau = _tau(mats) if profiles else None
        if tau is not None:
            profs[setting] = {"tau": tau.tolist(), "methods": {}}
        for m, (mat, fam) in mats.items():
            stats = {"iqm": B.iqm, "mean": B.mean}
            if tau is not None:
                stats["profile"] = lambda s, t=tau: B.profile(s, t)
            est = B.estimate(mat, stats, reps, seed)  # one resample set for every statistic of this matrix
            (iq, iq_ci), (mn, mn_ci) = est["iqm"], est["mean"]
            row = Aggregate(setting, m, fam, int(mat.shape[0]), float(iq), (float(iq_ci[0]), float(iq_ci[1])),
                            float(mn), (float(mn_ci[0]), float(mn_ci[1])))
            if base and m != base:
                _poi(row, mat, fam, *mats[base], reps, seed)
            rows.append(row)
            if tau is not None:
                pt, ci = est["profile"]
                profs[setting]["methods"][m] = {"profile": pt.tolist(), "ci_low": ci[0].tolist(),
                                                "ci_high": ci[1].tolist()}
    return Aggregates(rows, baselines, profs, notes)


def _baseline(methods: dict[str, list[Cell]]) -> str | None:
    cands = sorted(m for m, cs in methods.items() if cs[0].baseline)
    if not cands:
        return None
    plain = [m for m in cands if m == "prompt-dt"]
    return plain[0] if plain else cands[0]


def _poi(row: Aggregate, x: np.ndarray, xf: list[str], y: np.ndarray, yf: list[str], reps: int, seed: int) -> None:
    common = [f for f in xf if f in yf]
    if not common:
        return
    xs = x[:, [xf.index(f) for f in common]]  # [n_x, n_common]
    ys = y[:, [yf.index(f) for f in common]]  # [n_y, n_common]
    pt, ci = B.estimate_poi(xs, ys, reps, seed)
    row.poi, row.poi_ci, row.poi_families = pt, (float(ci[0]), float(ci[1])), common


def _tau(mats: dict[str, tuple[np.ndarray, list[str]]]) -> np.ndarray:
    """The profile thresholds of one setting: from min(0, lowest score) to max(100, highest)."""
    allv = np.concatenate([m.ravel() for m, _ in mats.values()])
    lo, hi = min(0.0, float(allv.min())), max(100.0, float(allv.max()))
    return np.linspace(lo, hi, PROFILE_POINTS)
