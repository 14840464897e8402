"""Cells (runs equal but for the training seed), their method labels and statistics.

A cell's method label is the ``method`` its runs store (the sweep's method name); for runs made before
runs stored it, the most specific named method of :data:`lpdt.methods.METHODS` whose overrides the config
satisfies (``prompt-dt``, ``lpdt-classifier`` ...), else the learner's label built from the backbone
(``lpdt-<lm>-<finetune>-<reg>``, ``random-init-...``, ``prompt-rein`` ...). Where two different cells of
one setting (family, data quality, ratio) would share a label, each label gets the config keys that tell
them apart, e.g. ``prompt-dt (train.lr=0.001)``.
"""

from __future__ import annotations

import functools
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import yaml

from lpdt.config import Config
from lpdt.learners import get_learner
from lpdt.methods import METHODS
from lpdt.registry import run_caveats
from lpdt.report.load import RunRecord, cell_config, flat_config
from lpdt.report.stats import DEFAULT_REPS, DEFAULT_SEED, MIN_SEEDS, bootstrap_ci, mean_std, normalize_tasks

IMPLIED_KEYS = ("model.variant", "model.prompt_embed")
"""Keys whose default a named method implies by not setting them (a Reinformer run is not ``prompt-dt``, nor a
Text-Embedding one ``lpdt``)."""
SETTING_KEYS = ("family", "family_tasks", "data_dir", "train.quality", "train.ratio")
"""Keys of the data setting a cell belongs to (not part of what distinguishes methods)."""


@functools.cache
def _defaults() -> dict[str, Any]:
    return flat_config(Config())


def _implied() -> dict[str, Any]:
    """:data:`IMPLIED_KEYS` at their defaults."""
    d = _defaults()
    return {k: d[k] for k in IMPLIED_KEYS}


def _matches(flat: dict[str, Any], overrides: Sequence[str]) -> bool:
    """Whether a run's flat config satisfies a method's overrides; ``eval.*`` ones (how a method is
    evaluated by default, e.g. Meta-DT's ``eval.target=dataset_max``) do not make the method."""
    want = _implied()
    for o in overrides:
        k, v = o.split("=", 1)
        if not k.startswith("eval."):
            want[k] = yaml.safe_load(v)
    return all(flat.get(k) == v for k, v in want.items())


def method_label(cfg: Config) -> str:
    """A method name for a run config: the ``method`` the run stores (``lpdt sweep`` writes it), else the
    most specific named method whose overrides the config satisfies, else its learner's label (see the
    module docstring)."""
    if cfg.method:
        return cfg.method
    flat = flat_config(cfg)
    named = [(len(ov), name) for name, ov in METHODS.items() if _matches(flat, ov)]
    if named:
        return max(named)[1]
    return get_learner(cfg).label(cfg)


def is_baseline(cfg: Config) -> bool:
    """Prompt-DT, the baseline the report compares with: its learner's
    :meth:`~lpdt.learners.base.Learner.is_baseline` (a scratch backbone with the DT variant and learned prompt
    embeddings)."""
    return get_learner(cfg).is_baseline(cfg)


@dataclass
class Cell:
    """Runs equal but for the training seed, with their statistics over training seeds."""

    label: str
    family: str
    quality: str
    ratio: float
    runs: list[RunRecord]
    config: dict[str, Any]
    mean: float = 0.0
    std: float = 0.0
    ci: tuple[float, float] = (0.0, 0.0)
    norm_scores: list[float] | None = None
    """Normalised score of each run (mean over its test tasks), or None (see ``norm_note``)."""
    norm_mean: float | None = None
    norm_std: float | None = None
    norm_ci: tuple[float, float] | None = None
    norm_note: str = ""
    notes: list[str] = field(default_factory=list)
    caveats: dict[str, list[str]] = field(default_factory=dict)
    """Run name -> what its learner reads in its metrics against trusting it (the registry's ``caveats``: CORRO's
    encoder at chance ...); tables mark such a cell ``‡``."""

    @property
    def n(self) -> int:
        return len(self.runs)

    @property
    def seeds(self) -> list[int]:
        return [r.train_seed for r in self.runs]

    @property
    def scores(self) -> list[float]:
        return [r.score for r in self.runs]

    @property
    def few_seeds(self) -> bool:
        return self.n < MIN_SEEDS

    @property
    def baseline(self) -> bool:
        return is_baseline(self.runs[0].cfg)

    def per_task(self) -> dict[str, float]:
        """Mean over training seeds of each test task's return."""
        tasks = self.runs[0].per_task
        return {t: float(np.mean([r.per_task.get(t, np.nan) for r in self.runs])) for t in tasks}

    def to_json(self) -> dict[str, Any]:
        return {
            "method": self.label, "family": self.family, "quality": self.quality, "ratio": self.ratio,
            "runs": [r.name for r in self.runs], "train_seeds": self.seeds, "scores": self.scores, "n": self.n,
            "mean": self.mean, "std": self.std, "ci95": list(self.ci), "few_seeds": self.few_seeds,
            "per_task": self.per_task(), "normalized": None if self.norm_scores is None else {
                "scores": self.norm_scores, "mean": self.norm_mean, "std": self.norm_std,
                "ci95": list(self.norm_ci or ())},
            "normalized_note": self.norm_note, "notes": self.notes, "caveats": self.caveats,
        }

    def caveat_note(self) -> str:
        """One line for a table's notes: which of its runs have caveats, and what they say ('' without any)."""
        if not self.caveats:
            return ""
        said = sorted({c for cs in self.caveats.values() for c in cs})
        return (f"{self.label} on {self.family} ({self.quality}, {self.ratio:g}): {len(self.caveats)} of {self.n} "
                f"run(s) ({', '.join(sorted(self.caveats))}): " + "; ".join(said))


def _freeze(d: dict[str, Any]) -> tuple:
    return tuple(sorted((k, repr(v)) for k, v in d.items()))


def build_cells(runs: Sequence[RunRecord], reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED) -> list[Cell]:
    """Group runs into cells and compute each cell's statistics (ordered by setting, then label)."""
    groups: dict[tuple, list[RunRecord]] = defaultdict(list)
    for r in runs:
        groups[_freeze(cell_config(r))].append(r)
    cells = []
    for members in groups.values():
        members = sorted(members, key=lambda r: (r.train_seed, r.name))
        first = members[0]
        named = next((r.cfg for r in members if r.cfg.method), first.cfg)  # a seed run before runs stored it
        cells.append(Cell(label=method_label(named), family=str(first.eval["family"]),
                          quality=first.cfg.train.quality, ratio=float(first.cfg.train.ratio), runs=members,
                          config=cell_config(first)))
    _disambiguate(cells)
    for c in cells:
        _fill_stats(c, reps, seed)
    return sorted(cells, key=lambda c: (c.family, c.quality, -c.ratio, c.label))


def _disambiguate(cells: list[Cell]) -> None:
    """Append the distinguishing config keys to labels that two cells of one setting share."""
    by: dict[tuple, list[Cell]] = defaultdict(list)
    for c in cells:
        by[(c.family, c.quality, c.ratio, c.label)].append(c)
    for same in by.values():
        if len(same) < 2:
            continue
        keys = sorted({k for c in same for k in c.config} - set(SETTING_KEYS))
        differ = [k for k in keys if len({repr(c.config.get(k)) for c in same}) > 1]
        for c in same:
            shown = ", ".join(f"{k}={_show(c.config.get(k))}" for k in differ[:3])
            c.label = f"{c.label} ({shown}{', ...' if len(differ) > 3 else ''})"


def _show(v: Any) -> str:
    if isinstance(v, tuple):
        return "[" + ",".join(map(str, v)) + "]"
    return str(v)


def _fill_stats(c: Cell, reps: int, seed: int) -> None:
    c.mean, c.std = mean_std(c.scores)
    c.caveats = {r.name: found for r in c.runs if (found := run_caveats(r.cfg, r.metrics))}
    c.ci = bootstrap_ci(c.scores, reps=reps, seed=seed)
    if c.few_seeds:
        c.notes.append(f"only {c.n} training seed{'s' if c.n != 1 else ''} (< {MIN_SEEDS}): its std and CI are "
                       "not reliable")
    dup = sorted({s for s in c.seeds if c.seeds.count(s) > 1})
    if dup:
        c.notes.append(f"training seed(s) {dup} appear more than once (runs {', '.join(r.name for r in c.runs)})")
    norms, missing = [], []
    for r in c.runs:
        per, why = normalize_tasks(r.per_task, r.eval.get("references"))
        if per is None:
            missing.append(f"{r.name}: {why}")
        else:
            norms.append(float(np.mean(list(per.values()))))
    if missing:
        c.norm_note = "no normalised score: " + "; ".join(missing)
        return
    c.norm_scores = norms
    c.norm_mean, c.norm_std = mean_std(norms)
    c.norm_ci = bootstrap_ci(norms, reps=reps, seed=seed)
