"""``lpdt report`` end to end: load runs, build cells, aggregate, render tables, JSON and plots."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from lpdt.config import parse_yaml
from lpdt.errors import ConfigError, DataError
from lpdt.report import tables as T
from lpdt.report.aggregate import Aggregates, aggregate
from lpdt.report.budget import budget_table, eval_labels
from lpdt.report.cells import Cell, build_cells
from lpdt.report.compute import ComputeRow, compute_rows, rows_to_json
from lpdt.report.load import Loaded, load_runs
from lpdt.report.stats import DEFAULT_REPS, DEFAULT_SEED

TABLES = ("cells", "1", "3", "7", "agg", "budget", "all")
SLOW_STAGE_S = 2.0
"""A report stage longer than this says so on stderr (``build_report(say=...)``)."""
"""What ``--table`` can ask for (``7`` is the compute table, ``agg`` the rliable aggregates)."""


class NothingToReport(DataError):
    """No run could be reported; ``skipped`` says, file by file, why."""

    def __init__(self, message: str, skipped: list[str]) -> None:
        super().__init__(message)
        self.skipped = skipped


@dataclass
class Report:
    """Everything ``lpdt report`` computed."""

    loaded: Loaded
    cells: list[Cell]
    agg: Aggregates | None
    compute: list[ComputeRow]
    reps: int
    seed: int
    notes: list[str] = field(default_factory=list)
    plots: list[Path] = field(default_factory=list)

    @property
    def skipped(self) -> list[str]:
        return self.loaded.skipped


def parse_targets(items: Sequence[str]) -> dict[str, float]:
    """``["ant_dir=650", ...]`` -> ``{"ant_dir": 650.0}`` (a bad item is one ConfigError)."""
    out = {}
    for it in items:
        fam, sep, val = it.partition("=")
        try:
            if not sep or not fam:
                raise ValueError
            out[fam] = float(val)
        except ValueError:
            raise ConfigError(f"--target {it!r} must look like FAMILY=SCORE, e.g. ant_dir=650") from None
    return out


def build_report(
    runs_dirs: Sequence[str | Path], checkpoint: str = "last", reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED,
    targets: Mapping[str, float] | None = None, aggregates: bool = True, plots: str | Path | None = None,
    profiles: bool = True, say: Callable[[str], None] | None = None,
) -> Report:
    """Read every evaluated run under ``runs_dirs`` and compute the report; DataError when nothing is reportable.

    ``aggregates=False`` skips the aggregates over families (no table but ``agg`` and ``1`` shows them),
    ``profiles=False`` their performance profiles (only the plots and the JSON show them); the plots
    need both. :func:`needs` says which a request needs. ``say(line)`` hears one line per stage that took longer
    than :data:`SLOW_STAGE_S` (reading the runs, the cells' bootstraps, the aggregates, the plots), so a long
    report is not silent; fast ones say nothing.
    """
    if reps < 1:
        raise ConfigError(f"--reps must be >= 1, got {reps}")
    tic = time.perf_counter()

    def stage(what: str) -> None:
        nonlocal tic
        took = time.perf_counter() - tic
        if say is not None and took > SLOW_STAGE_S:
            say(f"report: {what} took {took:.1f} s")
        tic = time.perf_counter()

    loaded = load_runs(runs_dirs, checkpoint)
    stage(f"reading {len(loaded.runs)} run(s)")
    if not loaded.runs:
        where = ", ".join(map(str, runs_dirs))
        detail = f"; {len(loaded.skipped)} file(s) or run(s) could not be used (listed above)" if loaded.skipped \
            else ""
        raise NothingToReport(f"nothing to report under {where} (no readable eval/{checkpoint}.json){detail}; "
                              + _what_to_report(runs_dirs), loaded.skipped)
    cells = build_cells(loaded.runs, reps=reps, seed=seed)
    stage(f"{len(cells)} cells and their bootstrap CIs")
    notes = list(loaded.notes)
    agg = None
    if aggregates or plots is not None:
        agg = aggregate(cells, reps=reps, seed=seed, profiles=profiles or plots is not None)
        stage("the aggregates over families")
    rep = Report(loaded, cells, agg, compute_rows(cells, targets), reps, seed, notes)
    if plots is not None:
        from lpdt.report.plots import write_plots

        rep.plots = write_plots(plots, cells, agg, rep.notes, reps, seed)
        stage(f"{len(rep.plots)} plots")
    return rep


def _what_to_report(runs_dirs: Sequence[str | Path]) -> str:
    """The hint of an empty report: a folder named like a sweep of sweeps (``results/table1-cpu``, which holds that
    sweep's report, its cells being in their studies' folders) is reported with ``--sweep``; else evaluate runs."""
    sweeps = Path("configs") / "sweeps"
    for d in runs_dirs:
        for f in sorted(sweeps.glob("*.yaml")) if sweeps.is_dir() else []:
            try:
                spec = parse_yaml(f.read_text()) or {}
            except Exception:  # noqa: BLE001 - a hint only: an unreadable sweep file is no candidate
                continue
            if isinstance(spec, dict) and spec.get("name") == Path(d).name and spec.get("include"):
                return (f"{d} is where sweep {f} keeps its report; its cells are in their own studies' folders: "
                        f"`lpdt report --sweep {f} runs_dir={Path(d).parent}`")
    return "evaluate runs with `lpdt eval RUN`"


def needs(which: str, json: bool = False, plots: bool = False) -> dict[str, bool]:
    """What ``build_report`` must compute for ``--table which`` (``--json``: everything; plots: all)."""
    full = json or plots
    return {"aggregates": full or which in ("1", "agg", "all"), "profiles": full}


def tables_of(rep: Report, which: str = "all") -> list[T.Table]:
    """The tables ``--table which`` asks for."""
    if which not in TABLES:
        raise ConfigError(f"--table {which!r} is not one of {', '.join(TABLES)}")
    out: list[T.Table] = []
    if which == "all":
        out.append(T.methods_table(rep.cells))
    if which in ("cells", "all"):
        out.append(T.cells_table(rep.cells))
    if which in ("1", "all"):
        t1 = T.table1(rep.cells)
        if not t1:
            rep.notes.append("Table 1: no cell on the full data (train.ratio=1.0)")
        out += t1
        paper = T.paper_table1(rep.cells)
        if paper is not None:  # the paper's table whole, then ours in its shape, to read side by side
            out.append(paper)
            out += T.table1_paper_order(rep.cells)
        if which == "1" and rep.agg is not None and any(r.setting.endswith("ratio 1") for r in rep.agg.rows):
            out.append(T.aggregates_table(rep.agg, ratio=1.0))
    if which in ("3", "all"):
        out += T.table3(rep.cells)
    if which in ("agg", "all"):
        if rep.agg is None:
            if which == "agg":
                raise ConfigError("the aggregates were not computed (build_report(aggregates=False))")
        elif rep.agg.rows:
            out.append(T.aggregates_table(rep.agg))
        else:
            rep.notes.append("aggregates: no cell has normalised scores (no references in the eval files)")
            rep.notes.extend(rep.agg.notes)
    if which in ("budget", "all"):
        bt = budget_table(rep.cells)
        if bt is not None:
            out.append(bt)
            out += [t for lab in eval_labels(rep.cells) if (t := budget_table(rep.cells, label=lab)) is not None]
        elif which == "budget":
            rep.notes.append("return against budget: no cell has full evaluations at two or more steps (train with "
                             "eval.steps=[...], e.g. configs/sweeps/budget_cheetah_dir_cpu.yaml)")
    if which in ("7", "all"):
        out.append(T.compute_table(rep.compute))
    return out


def render(rep: Report, fmt: str = "markdown", which: str = "all") -> str:
    """The asked tables in ``markdown`` or ``latex``, then the report's notes and plots."""
    if fmt not in ("markdown", "latex"):
        raise ConfigError(f"--format {fmt!r} must be markdown or latex")
    tabs = tables_of(rep, which)
    extra = [*rep.notes, *(f"plot: {p}" for p in rep.plots)]
    if fmt == "markdown":
        text = T.markdown(tabs)
        return text + ("\n**Notes**\n\n" + "\n".join(f"- {n}" for n in extra) + "\n" if extra else "")
    return T.latex(tabs) + ("\n" + "\n".join(f"% {n}" for n in extra) + "\n" if extra else "")


def to_json(rep: Report) -> dict[str, Any]:
    """Machine-readable report: runs, cells, aggregates, compute rows, skipped files, notes, plots."""
    return {
        "bootstrap": {"reps": rep.reps, "seed": rep.seed, "level": 0.95, "method": "percentile"},
        "runs": [{"name": r.name, "path": str(r.path), "eval": str(r.eval_path), "train_seed": r.train_seed,
                  "per_task": r.per_task, "score": r.score} for r in rep.loaded.runs],
        "cells": [c.to_json() for c in rep.cells],
        "aggregates": None if rep.agg is None else rep.agg.to_json(),
        "compute": rows_to_json(rep.compute),
        "skipped": rep.skipped, "notes": rep.notes, "plots": [str(p) for p in rep.plots],
    }
