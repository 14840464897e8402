"""PNG plots of a report (matplotlib's Agg canvas, no display needed).

- ``curve_<family>_<setting>.png``: learning curves, one line per method: the mean over training
  seeds of the eval-during-training return (``metrics.jsonl`` records with ``eval_return``) with a
  95 % percentile-bootstrap band over seeds; methods without such records are listed in the notes;
- ``ratio_<family>_<quality>.png``: return against the data ratio (log axis), 95 % CI error bars;
- ``aggregate_<setting>.png``: IQM and mean normalised score per method with 95 % stratified CIs;
- ``profile_<setting>.png``: performance profiles (share of runs × families above τ) with CI bands;
- ``budget_<family>_<setting>.png`` and ``loss_<family>_<setting>.png``: return against training budget (the full
  evaluations of ``eval.steps``) and the training loss, 95 % bands over seeds (:mod:`lpdt.report.budget`).

Each method keeps one colour in every plot (:func:`method_colour`).
"""

from __future__ import annotations

import re
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lpdt.errors import MissingDependency
from lpdt.report.aggregate import Aggregates, setting_name
from lpdt.report.budget import budget_curve, loss_curve
from lpdt.report.cells import Cell
from lpdt.report.stats import DEFAULT_REPS, DEFAULT_SEED, bootstrap_ci
from lpdt.utils import atomic_path


def _figure(w: float = 6.0, h: float = 4.0) -> Any:
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError as e:
        raise MissingDependency(f"plots need matplotlib ({e}): pip install 'lpdt[report]'") from None
    fig = Figure(figsize=(w, h), dpi=100)
    FigureCanvasAgg(fig)
    return fig


def _slug(s: str) -> str:
    return re.sub(r"[^A-Za-z0-9._]+", "-", s).strip("-")


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format="png")
    return path


METHOD_COLOURS = {
    "prompt-dt": "#1f77b4", "lpdt-classifier": "#d62728", "lpdt-infonce": "#ff7f0e", "random-init": "#7f7f7f",
    "meta-dt": "#2ca02c", "corro": "#9467bd", "csro": "#8c564b", "prompt-rein": "#17becf",
    "lpdt-rein-classifier": "#e377c2", "lpdt-rein-infonce": "#bcbd22",
}
"""The built-in named methods' colours (matplotlib's tab10), the same in every plot of every report."""

_OTHER_COLOURS = ("#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#e6550d", "#31a354",
                  "#756bb1", "#636363", "#6baed6", "#fd8d3c")


def method_colour(label: str) -> str:
    """A method's colour: its own (:data:`METHOD_COLOURS`, by the label's name before any ``(...)``), else one
    fixed by the label's text (the same in every plot and every report, whatever else is drawn)."""
    base = label.split(" (")[0]
    if base in METHOD_COLOURS:
        return METHOD_COLOURS[base]
    return _OTHER_COLOURS[sum(map(ord, label)) % len(_OTHER_COLOURS)]


_MARKERS = ("o", "s", "^", "D", "v", "P", "X", "<", ">", "*")
_LINES = ("-", "--", "-.", ":")


def method_style(label: str) -> dict[str, str]:
    """A method's colour (:func:`method_colour`), marker and line style, the same in every plot: two methods whose
    lines coincide (CORRO and CSRO at one return on Cheetah-vel) stay apart by marker and dash."""
    names = list(METHOD_COLOURS)
    base = label.split(" (")[0]
    i = names.index(base) if base in names else sum(map(ord, label))
    return {"color": method_colour(label), "marker": _MARKERS[i % len(_MARKERS)],
            "linestyle": _LINES[i % len(_LINES)]}


def curve(cell: Cell, reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED) -> dict[str, list[float]] | None:
    """Mean and 95 % CI over training seeds of the eval return at each logged step (None without records)."""
    by_step: dict[int, list[float]] = defaultdict(list)
    for r in cell.runs:
        for rec in r.eval_records:
            by_step[int(rec["step"])].append(float(rec["eval_return"]))
    if not by_step:
        return None
    steps = sorted(by_step)
    cis = [bootstrap_ci(by_step[s], reps=reps, seed=seed) for s in steps]
    return {"step": steps, "mean": [float(np.mean(by_step[s])) for s in steps], "lo": [c[0] for c in cis],
            "hi": [c[1] for c in cis], "n": [len(by_step[s]) for s in steps]}


def learning_curves(cells: Sequence[Cell], out: Path, notes: list[str], reps: int = DEFAULT_REPS,
                    seed: int = DEFAULT_SEED) -> list[Path]:
    groups: dict[tuple[str, str], list[Cell]] = defaultdict(list)
    for c in cells:
        groups[(c.family, setting_name(c.quality, c.ratio))].append(c)
    paths = []
    for (fam, setting), cs in sorted(groups.items()):
        curves = {c.label: curve(c, reps, seed) for c in cs}
        missing = sorted(m for m, v in curves.items() if v is None)
        if missing:
            notes.append(f"learning curves ({fam}, {setting}): no eval-during-training records for "
                         f"{', '.join(missing)} (train with train.eval_every)")
        drawn = {m: v for m, v in curves.items() if v is not None}
        if not drawn:
            continue
        few = sorted(m for m, v in drawn.items() if min(v["n"]) < 3)
        if few:
            notes.append(f"learning curves ({fam}, {setting}): the bands of {', '.join(few)} come from fewer than 3 "
                         "training seeds at some steps: the 95% CI there is not reliable")
        fig = _figure()
        ax = fig.add_subplot()
        for m, v in sorted(drawn.items()):
            ax.plot(v["step"], v["mean"], label=m, markevery=max(1, len(v["step"]) // 8), **method_style(m))
            ax.fill_between(v["step"], v["lo"], v["hi"], color=method_colour(m), alpha=0.2)
        ax.set(xlabel="training step", ylabel="return on test tasks (band: 95% CI over seeds)",
               title=f"{fam} ({setting})")
        ax.legend(fontsize=8)
        paths.append(_save(fig, out / f"curve_{_slug(fam)}_{_slug(setting)}.png"))
    return paths


def ratio_plots(cells: Sequence[Cell], out: Path, notes: list[str]) -> list[Path]:
    groups: dict[tuple[str, str], list[Cell]] = defaultdict(list)
    for c in cells:
        groups[(c.family, c.quality)].append(c)
    paths = []
    for (fam, q), cs in sorted(groups.items()):
        if len({c.ratio for c in cs}) < 2:
            notes.append(f"return vs data ratio ({fam}, {q}): only one ratio, no plot")
            continue
        fig = _figure()
        ax = fig.add_subplot()
        by: dict[str, list[Cell]] = defaultdict(list)
        for c in cs:
            by[c.label].append(c)
        for m, mc in sorted(by.items()):
            mc = sorted(mc, key=lambda c: c.ratio)
            x, y = [c.ratio for c in mc], np.array([c.mean for c in mc])
            err = np.array([[c.mean - c.ci[0] for c in mc], [c.ci[1] - c.mean for c in mc]])  # [2, n]
            ax.errorbar(x, y, yerr=err, capsize=3, label=m, **method_style(m))
        ax.set_xscale("log")
        ax.set(xlabel="data ratio", ylabel="return on test tasks", title=f"{fam} ({q} data)")
        ax.legend(fontsize=8)
        paths.append(_save(fig, out / f"ratio_{_slug(fam)}_{_slug(q)}.png"))
    return paths


def aggregate_plots(agg: Aggregates, out: Path) -> list[Path]:
    paths = []
    for setting in sorted({r.setting for r in agg.rows}):
        rows = sorted((r for r in agg.rows if r.setting == setting), key=lambda r: r.method, reverse=True)
        fig = _figure(8.0, 1.0 + 0.45 * len(rows))
        for k, (name, pt, ci) in enumerate((("IQM", "iqm", "iqm_ci"), ("mean", "mean", "mean_ci"))):
            ax = fig.add_subplot(1, 2, k + 1)
            for i, r in enumerate(rows):
                lo, hi = getattr(r, ci)
                ax.barh(i, hi - lo, left=lo, height=0.6, alpha=0.4, color=f"C{i}")
                ax.plot([getattr(r, pt)] * 2, [i - 0.3, i + 0.3], color="k")
            ax.set_yticks(range(len(rows)), [r.method for r in rows] if k == 0 else [""] * len(rows))
            ax.set_xlabel(f"{name} normalised score")
        fig.suptitle(setting)
        paths.append(_save(fig, out / f"aggregate_{_slug(setting)}.png"))
    return paths


def profile_plots(agg: Aggregates, out: Path) -> list[Path]:
    paths = []
    for setting, prof in sorted(agg.profiles.items()):
        fig = _figure()
        ax = fig.add_subplot()
        for m, v in sorted(prof["methods"].items()):
            (line,) = ax.plot(prof["tau"], v["profile"], label=m)
            ax.fill_between(prof["tau"], v["ci_low"], v["ci_high"], color=line.get_color(), alpha=0.2)
        ax.set(xlabel="normalised score τ", ylabel="fraction of runs with score > τ", title=setting)
        ax.legend(fontsize=8)
        paths.append(_save(fig, out / f"profile_{_slug(setting)}.png"))
    return paths


def budget_plots(cells: Sequence[Cell], out: Path, reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED) -> list[Path]:
    """``budget_<family>_<setting>.png`` (return against training steps) and ``loss_<family>_<setting>.png`` for
    each family and data setting with at least one budget curve (:func:`lpdt.report.budget.budget_curve`)."""
    groups: dict[tuple[str, str], list[Cell]] = defaultdict(list)
    for c in cells:
        groups[(c.family, setting_name(c.quality, c.ratio))].append(c)
    paths = []
    for (fam, setting), cs in sorted(groups.items()):
        ret = {c.label: v for c in cs if (v := budget_curve(c, reps, seed)) is not None}
        if not ret:
            continue
        loss = {c.label: v for c in cs if c.label in ret and (v := loss_curve(c, reps, seed)) is not None}
        for kind, data, ylabel in (("budget", ret, "return on test tasks (band: 95% CI over seeds)"),
                                   ("loss", loss, "training loss (band: 95% CI over seeds)")):
            if not data:
                continue
            fig = _figure()
            ax = fig.add_subplot()
            for m, v in sorted(data.items()):
                style = method_style(m) if kind == "budget" else {**method_style(m), "marker": ""}
                ax.plot(v["step"], v["mean"], label=m, **style)
                ax.fill_between(v["step"], v["lo"], v["hi"], color=method_colour(m), alpha=0.2)
            ax.set(xlabel="training step", ylabel=ylabel, title=f"{fam} ({setting})")
            if kind == "loss":
                ax.set_yscale("log")
            ax.legend(fontsize=8)
            paths.append(_save(fig, out / f"{kind}_{_slug(fam)}_{_slug(setting)}.png"))
    return paths


def write_plots(out: str | Path, cells: Sequence[Cell], agg: Aggregates | None, notes: list[str],
                reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED) -> list[Path]:
    """Every plot into ``out`` (created); returns the files written, appends what was not drawn to ``notes``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = learning_curves(cells, out, notes, reps, seed) + ratio_plots(cells, out, notes) + \
        budget_plots(cells, out, reps, seed)
    if agg is not None and agg.rows:
        paths += aggregate_plots(agg, out) + profile_plots(agg, out)
    else:
        notes.append("aggregate plots: no aggregates (no run has normalised scores)")
    return paths
