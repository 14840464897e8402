"""Before / after a change of method, on committed study results: two runs folders side by side.

Fidelity round two re-ran the Cheetah study's Prompt-DT and LPDT cells on the reference path
(``configs/sweeps/cheetah_cpu_r2.yaml``); the earlier cells stay committed. This prints, per family, data
ratio and method, the return (mean ± std over training seeds, 95 % bootstrap CI), the normalised score
(0 = random, 100 = the expert data *each run was trained on*: the two studies may use data collected
on different machines) and rliable's P(> Prompt-DT of the same folder), before and after; and plots a
regulariser's training loss against the step, before and after (mean over seeds, min-max band).

    .venv/bin/python benchmarks/before_after.py results/cheetah-cpu results/cheetah-cpu-r2 \\
        --methods prompt-dt lpdt-classifier lpdt-infonce --loss infonce_loss \\
        --plot docs/img/cheetah-cpu-r2/infonce_loss_before_after.png --json results/cheetah-cpu-r2/before_after.json

Uses ``lpdt.report`` for every number (the same cells, CIs and aggregates as ``lpdt report``).
"""

from __future__ import annotations

import argparse
import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from lpdt.report.build import build_report


def _cells(folder: str, methods: Sequence[str], reps: int) -> tuple[dict[tuple, Any], dict[tuple, Any]]:
    """The report's cells of ``methods`` by (family, ratio, method), and P(> Prompt-DT) per family and ratio
    (rliable's probability of improvement on normalised scores, one family at a time)."""
    from lpdt.report.aggregate import aggregate

    rep = build_report([folder], reps=reps, aggregates=False)
    cells = {(c.family, c.ratio, c.label): c for c in rep.cells if c.label in methods}
    poi = {}
    for fam in sorted({c.family for c in rep.cells}):
        np.random.seed(0)  # rliable draws from the global state too: the same CIs on every call
        agg = aggregate([c for c in rep.cells if c.family == fam and c.label in methods], reps=reps)
        for row in agg.rows:
            if row.poi is not None:
                poi[(fam, float(row.setting.rsplit(" ", 1)[-1]), row.method)] = (row.poi, row.poi_ci)
    return cells, poi


def _fmt(c: Any) -> str:
    if c is None:
        return "—"
    return f"{c.mean:.1f} ± {c.std:.1f} [{c.ci[0]:.1f}, {c.ci[1]:.1f}] (n={c.n})"


def _fmt_norm(c: Any) -> str:
    if c is None or c.norm_mean is None:
        return "—"
    return f"{c.norm_mean:.1f} ± {c.norm_std:.1f}"


def _fmt_poi(p: Any) -> str:
    if p is None:
        return "—"
    return f"{p[0]:.2f} [{p[1][0]:.2f}, {p[1][1]:.2f}]"


def loss_curve(cell: Any, key: str) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """Steps and the mean, min and max over the cell's runs of metric ``key`` (None when no run logs it)."""
    per_run = []
    for r in cell.runs:
        recs = {int(m["step"]): float(m[key]) for m in r.metrics if key in m and "step" in m}
        if recs:
            per_run.append(recs)
    if not per_run:
        return None
    steps = sorted(set.intersection(*(set(d) for d in per_run)))
    arr = np.array([[d[s] for s in steps] for d in per_run])  # [runs, steps]
    return np.array(steps), arr.mean(0), arr.min(0), arr.max(0)


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("before")
    ap.add_argument("after")
    ap.add_argument("--methods", nargs="+", default=["prompt-dt", "lpdt-classifier", "lpdt-infonce"])
    ap.add_argument("--loss", default="infonce_loss", help="metric of metrics.jsonl to plot before/after")
    ap.add_argument("--plot", default=None, help="PNG path of the loss plot")
    ap.add_argument("--json", default=None, help="write the table as JSON here")
    ap.add_argument("--reps", type=int, default=2000, help="bootstrap resamples of the CIs and P(> Prompt-DT)")
    args = ap.parse_args(argv)

    before, poi_b = _cells(args.before, args.methods, args.reps)
    after, poi_a = _cells(args.after, args.methods, args.reps)
    keys = sorted(set(after) | set(before), key=lambda k: (k[0], -k[1], args.methods.index(k[2])))
    print("| family | ratio | method | return before | return after | normalised before | normalised after "
          "| P(> Prompt-DT) before | after |")
    print("|---|---|---|---|---|---|---|---|---|")
    rows = []
    for k in keys:
        b, a = before.get(k), after.get(k)
        print(f"| {k[0]} | {k[1]:g} | {k[2]} | {_fmt(b)} | {_fmt(a)} | {_fmt_norm(b)} | {_fmt_norm(a)} "
              f"| {_fmt_poi(poi_b.get(k))} | {_fmt_poi(poi_a.get(k))} |")
        rows.append({"family": k[0], "ratio": k[1], "method": k[2],
                     "before": None if b is None else b.to_json(), "after": None if a is None else a.to_json(),
                     "poi_before": poi_b.get(k), "poi_after": poi_a.get(k)})
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(rows, indent=1, default=float) + "\n")
    if args.plot and after:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        groups = sorted({(k[0], k[1]) for k in after  # the settings run after, with a run that logs the loss
                         if any(loss_curve(after[k], args.loss) is not None for _ in [0])})
        fig, axes = plt.subplots(1, max(1, len(groups)), figsize=(4.2 * max(1, len(groups)), 3.2), squeeze=False)
        for ax, (fam, ratio) in zip(axes[0], groups, strict=False):
            for name, cells, style in (("before", before, "--"), ("after", after, "-")):
                for m in args.methods:
                    c = cells.get((fam, ratio, m))
                    got = None if c is None else loss_curve(c, args.loss)
                    if got is None:
                        continue
                    s, mean, lo, hi = got
                    line = ax.plot(s, mean, style, label=f"{m} {name} (n={c.n})")[0]
                    ax.fill_between(s, lo, hi, color=line.get_color(), alpha=0.15)
            ax.set_title(f"{fam}, ratio {ratio:g}")
            ax.set_xlabel("training step")
            ax.set_ylabel(args.loss)
            ax.set_yscale("log")
            ax.legend(fontsize=7)
        fig.tight_layout()
        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.plot, dpi=110)
        print(f"plot: {args.plot}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
