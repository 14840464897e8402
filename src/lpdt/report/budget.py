"""Return against training budget: the full evaluations a run has at several of its checkpoints.

A run trained with ``eval.steps=[2000, 5000, 10000]`` (a sweep cell evaluates those checkpoints when it finishes)
holds ``eval/2000.json``, ``eval/5000.json``, ... beside its own ``eval/last.json`` (the last step). For every cell
with at least two such points the report gives a table (one row per cell, one column per step: mean ± std
[95 % CI] over training seeds) and, with ``--plots``, ``budget_<family>_<setting>.png`` (return against steps,
95 % bootstrap band over seeds, one line per method) and ``loss_<family>_<setting>.png`` (the training loss
logged in ``metrics.jsonl``, the same bands; :func:`lpdt.report.plots.budget_plots`). Those are the curves that
say whether a gap between methods closes, flips or stays as the budget grows.

The same checkpoints evaluated again under another evaluation setting (``lpdt eval RUN eval.checkpoint=STEP
eval.target=1500 eval.label=target1500`` writes ``eval/<STEP>_target1500.json``; ``eval/last_<label>.json`` for
the last step) make one more table per label (:func:`eval_labels`, ``budget_table(cells, label=...)``).
"""

from __future__ import annotations

import json
from collections import defaultdict
from collections.abc import Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from lpdt.config import Config
from lpdt.learners import get_learner
from lpdt.report.cells import Cell
from lpdt.report.stats import DEFAULT_REPS, DEFAULT_SEED, bootstrap_ci, mean_std
from lpdt.report.tables import FEW_NOTE, Entry, Table, family_key, mark_best, method_key


def _parse(stem: str, cfg: Config | None) -> tuple[int, str | None] | None:
    """A step evaluation's file name -> (step, ``eval.label`` or None); None for any other file. The run's learner
    names its files (:meth:`~lpdt.learners.base.Learner.result_label`: ``2000``, ``2000_own`` for an evaluation
    from its own online episodes, ``2000_target1500`` for a labelled one), so a method's suffix is never read as a
    label; without ``cfg`` the plain names (``<step>[_<label>]``)."""
    head = stem.partition("_")[0]
    if not head.isdigit():
        return None
    base = head if cfg is None else get_learner(cfg).result_label(cfg, replace(cfg.eval, checkpoint=head, label=""))
    if stem == base:
        return int(head), None
    return (int(head), stem[len(base) + 1:]) if stem.startswith(base + "_") else None


def _last_name(cfg: Config | None, label: str) -> str:
    """The file name of the last step's evaluation under ``label`` (``last_<label>``, ``last_own_<label>``)."""
    return f"last_{label}" if cfg is None else get_learner(cfg).result_label(
        cfg, replace(cfg.eval, checkpoint="last", label=label))


def eval_labels(cells: Sequence[Cell]) -> list[str]:
    """The ``eval.label`` suffixes of the cells' labelled step evaluations (``eval/<step>_<label>.json``), sorted."""
    out: set[str] = set()
    for c in cells:
        for r in c.runs:
            ev = Path(r.path) / "eval"
            for f in ev.glob("*_*.json") if ev.is_dir() else []:
                if (got := _parse(f.stem, r.cfg)) is not None and got[1]:
                    out.add(got[1])
    return sorted(out)


def _mean(f: Path) -> float | None:
    try:
        return float(json.loads(f.read_text())["mean"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def run_points(path: Path, last: dict[str, Any], steps: int, label: str | None = None,
               cfg: Config | None = None) -> dict[int, float]:
    """``{step: mean return}`` of one run: its ``eval/<step>.json`` files (full evaluations of checkpoints) and
    its own evaluation (``last``: at the step it records, else ``train.steps``). With ``label``, the
    ``eval/<step>_<label>.json`` files instead and ``eval/last_<label>.json`` at the last step (none there: no
    point there). ``cfg`` (the run's config) names the files as its learner does (:func:`_parse`). Unreadable
    files are skipped."""
    out: dict[int, float] = {}
    ev = Path(path) / "eval"
    for f in ev.glob("*.json") if ev.is_dir() else []:
        got = _parse(f.stem, cfg)
        if got is not None and got[1] == label and (v := _mean(f)) is not None:
            out[got[0]] = v
    step = int(last.get("step") if isinstance(last.get("step"), int) else steps)
    if label is None:
        out[step] = float(last["mean"])
    elif (v := _mean(ev / f"{_last_name(cfg, label)}.json")) is not None:
        out[step] = v
    return dict(sorted(out.items()))


def budget_curve(cell: Cell, reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED,
                 label: str | None = None) -> dict[str, list[Any]] | None:
    """Mean, std and 95 % CI over training seeds of the return at each evaluated step (with ``label``: of that
    label's evaluations); None with fewer than 2 steps. A step some seeds lack is shown over the seeds that have
    it (``n``)."""
    by_step: dict[int, list[float]] = defaultdict(list)
    for r in cell.runs:
        for s, v in run_points(r.path, r.eval, r.cfg.train.steps, label, r.cfg).items():
            by_step[s].append(v)
    if len(by_step) < 2:
        return None
    steps = sorted(by_step)
    ms = [mean_std(by_step[s]) for s in steps]
    cis = [bootstrap_ci(by_step[s], reps=reps, seed=seed) for s in steps]
    return {"step": steps, "mean": [m for m, _ in ms], "std": [s for _, s in ms], "lo": [c[0] for c in cis],
            "hi": [c[1] for c in cis], "n": [len(by_step[s]) for s in steps]}


def budget_table(cells: Sequence[Cell], reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED,
                 label: str | None = None) -> Table | None:
    """One row per cell with a budget curve, one column per evaluated step; None when no cell has one. With
    ``label``: the table of that label's evaluations of the same checkpoints."""
    curves = {id(c): budget_curve(c, reps, seed, label) for c in cells}
    have = [c for c in cells if curves[id(c)] is not None]
    if not have:
        return None
    have.sort(key=lambda c: (family_key(c.family), c.quality, -c.ratio, method_key(have, c.label)))
    steps = sorted({s for c in have for s in curves[id(c)]["step"]})
    rows = []
    for c in have:
        v = curves[id(c)]
        at = {s: i for i, s in enumerate(v["step"])}
        rows.append([Entry(text=c.label), Entry(text=c.family), Entry(text=f"{c.quality}, {c.ratio:g}")]
                    + [Entry(mean=v["mean"][at[s]], std=v["std"][at[s]], ci=(v["lo"][at[s]], v["hi"][at[s]]),
                             few=v["n"][at[s]] < 3) if s in at else Entry(text="–") for s in steps])
    for j in range(3, 3 + len(steps)):  # best per step among the cells of one family and data setting
        groups: dict[tuple[str, str, float], list[Entry]] = defaultdict(list)
        for c, row in zip(have, rows, strict=True):
            groups[(c.family, c.quality, c.ratio)].append(row[j])
        for es in groups.values():
            mark_best(es)
    title = "Return against training budget (full evaluations of the checkpoints in eval.steps)"
    if label is not None:
        title = (f"Return against training budget, eval.label={label} (the same checkpoints evaluated again: "
                 f"eval/<step>_{label}.json)")
    t = Table(title,
              ["method", "family", "data, ratio", *(f"step {s:,}" for s in steps)], rows,
              ["mean ± std [95% CI] over training seeds of each run's full evaluation at that step; best and "
               "second best per step among the cells of one family and data setting"])
    if any(e.few for row in rows for e in row):
        t.notes.append(FEW_NOTE)
    return t


def loss_curve(cell: Cell, reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED) -> dict[str, list[Any]] | None:
    """Mean and 95 % CI over training seeds of the logged training loss at each logged step."""
    by_step: dict[int, list[float]] = defaultdict(list)
    for r in cell.runs:
        for rec in r.metrics:
            if isinstance(rec.get("loss"), (int, float)) and rec.get("step", 0) > 0:
                by_step[int(rec["step"])].append(float(rec["loss"]))
    if len(by_step) < 2:
        return None
    steps = sorted(by_step)
    cis = [bootstrap_ci(by_step[s], reps=reps, seed=seed) for s in steps]
    return {"step": steps, "mean": [float(np.mean(by_step[s])) for s in steps], "lo": [c[0] for c in cis],
            "hi": [c[1] for c in cis]}
