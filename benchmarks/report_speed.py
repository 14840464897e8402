"""``lpdt report``'s aggregates: the vectorised bootstrap against rliable's loop, side by side in one run.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/report_speed.py [--reps 2000] [--runs-dir DIR ...] \
        [--out results/report-speed.json]

Two workloads: a synthetic Table 1 in a temporary folder (5 families x 9 methods x 3 training seeds x
2 data ratios = 270 hand-made runs, 5 test tasks each), and the committed study runs (``--runs-dir``,
default every ``results/cheetah-cpu*`` folder). For each: the seconds of the whole report with every
aggregate (IQM, mean, P(> Prompt-DT), profiles -- what ``--json`` computes; plots excluded), of
``--table 1`` alone (no profiles), and of the same aggregates through rliable's
``get_interval_estimates`` (the way lpdt computed them before: one call per statistic, arch's Python
loop over resamples), with the largest difference between the two sets of estimates (the same random
stream: rliable reads the global RNG, seeded as it would be).
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
import warnings
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # tests.report.helpers: the hand-made run folders of the report's tests

from tests.report.helpers import make_run, refs  # noqa: E402

from lpdt.methods import METHODS  # noqa: E402
from lpdt.report.aggregate import PROFILE_POINTS, aggregate, score_matrix, setting_name  # noqa: E402
from lpdt.report.build import build_report, needs, render  # noqa: E402
from lpdt.report.cells import build_cells  # noqa: E402
from lpdt.report.load import load_runs  # noqa: E402

FAMILIES = ("cheetah_dir", "cheetah_vel", "ant_dir", "point_robot", "reach")
TABLE1_METHODS = ("prompt-dt", "prompt-rein", "corro", "csro", "meta-dt", "lpdt-classifier", "lpdt-infonce",
                  "lpdt-rein", "random-init")


def synthetic_table1(root: Path) -> Path:
    """270 run folders: every family x method x seed x ratio, returns drawn per method and task."""
    rs = np.random.RandomState(0)
    tasks = [str(t) for t in range(5)]
    r = refs({t: 0.0 for t in tasks}, {t: 100.0 for t in tasks})
    for fam in FAMILIES:
        for mi, m in enumerate(TABLE1_METHODS):
            for ratio in (1.0, 0.1):
                for seed in range(3):
                    per_task = {t: float(40 + 5 * mi + rs.normal(0, 10)) for t in tasks}
                    make_run(root, f"{m}_{fam}_r{ratio}_s{seed}", per_task, *METHODS[m], f"family={fam}",
                             f"train.ratio={ratio}", f"method={m}", seed=seed, references=r)
    return root


def rliable_aggregates(cells, reps: int, seed: int) -> dict:
    """lpdt's aggregates computed the old way: rliable's get_interval_estimates, one call per statistic."""
    from rliable import library, metrics

    def est(data, func):
        np.random.seed(seed)  # the stream rliable actually reads (it ignores random_state)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            pt, ci = library.get_interval_estimates({"k": data}, func, reps=reps,
                                                    random_state=np.random.RandomState(seed))
        return np.asarray(pt["k"]).ravel(), np.asarray(ci["k"])

    out: dict = {}
    by: dict = {}
    for c in cells:
        if c.norm_scores is not None:
            by.setdefault(setting_name(c.quality, c.ratio), {}).setdefault(c.label, []).append(c)
    for setting, methods in by.items():
        both = {m: score_matrix(cs) for m, cs in sorted(methods.items())}
        mats = {m: mat for m, (mat, _) in both.items()}
        allv = np.concatenate([m.ravel() for m in mats.values()])
        tau = np.linspace(min(0.0, allv.min()), max(100.0, allv.max()), PROFILE_POINTS)
        base = both.get("prompt-dt")
        for m, mat in mats.items():
            pt, ci = est(mat, lambda x: np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x)]))
            row = {"iqm": pt[0], "iqm_ci": ci[:, 0], "mean": pt[1], "mean_ci": ci[:, 1]}
            if base is not None and m != "prompt-dt":
                fams, (bmat, bfams) = both[m][1], base
                common = [f for f in fams if f in bfams]  # the families both have, as lpdt's aggregate takes them
                if common:
                    x, y = mat[:, [fams.index(f) for f in common]], bmat[:, [bfams.index(f) for f in common]]
                    row["poi"], row["poi_ci"] = est(
                        [x, y], lambda a, b: np.array([metrics.probability_of_improvement(a, b)]))
            row["profile"], row["profile_ci"] = est(mat, lambda s, t=tau: library.score_distributions(s, t))
            out[(setting, m)] = row
    return out


def max_difference(ours, theirs: dict) -> float:
    """Largest absolute difference between our aggregates and rliable's, over every estimate and bound."""
    diffs = []
    for r in ours.rows:
        t = theirs[(r.setting, r.method)]
        diffs += [abs(r.iqm - t["iqm"]), abs(r.mean - t["mean"]), *np.abs(np.subtract(r.iqm_ci, t["iqm_ci"])),
                  *np.abs(np.subtract(r.mean_ci, t["mean_ci"]))]
        if r.poi is not None:
            diffs += [abs(r.poi - t["poi"][0]), *np.abs(np.subtract(r.poi_ci, t["poi_ci"].ravel()))]
        p = ours.profiles[r.setting]["methods"][r.method]
        diffs += [*np.abs(np.subtract(p["profile"], t["profile"])),
                  *np.abs(np.subtract(p["ci_low"], t["profile_ci"][0])),
                  *np.abs(np.subtract(p["ci_high"], t["profile_ci"][1]))]
    return float(max(diffs))


def timed(fn):
    tic = time.perf_counter()
    out = fn()
    return out, time.perf_counter() - tic


def workload(name: str, dirs: list[Path], reps: int, seed: int) -> dict:
    rep_all, t_all = timed(lambda: build_report(dirs, reps=reps, seed=seed, **needs("all", json=True)))
    _, t1 = timed(lambda: render(build_report(dirs, reps=reps, seed=seed, **needs("1")), "markdown", "1"))
    cells = build_cells(load_runs(dirs).runs, reps=reps, seed=seed)
    ours, t_ours = timed(lambda: aggregate(cells, reps=reps, seed=seed))
    theirs, t_rl = timed(lambda: rliable_aggregates(cells, reps, seed))
    res = {"workload": name, "runs": len(rep_all.loaded.runs), "cells": len(rep_all.cells),
           "aggregate_rows": len(ours.rows), "report_all_s": round(t_all, 2), "report_table1_s": round(t1, 2),
           "aggregates_vectorised_s": round(t_ours, 3), "aggregates_rliable_s": round(t_rl, 2),
           "speedup": round(t_rl / t_ours, 1), "max_abs_difference": max_difference(ours, theirs)}
    print(json.dumps(res), flush=True)
    return res


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=2000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--runs-dir", nargs="*", type=Path, default=None)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--workloads", default="synthetic,committed", help="which of the two to time")
    args = ap.parse_args()
    results = []
    if "synthetic" in args.workloads:
        with tempfile.TemporaryDirectory() as tmp:
            results.append(workload("synthetic Table 1 (5 families x 9 methods x 3 seeds x 2 ratios)",
                                    [synthetic_table1(Path(tmp))], args.reps, args.seed))
    dirs = args.runs_dir if args.runs_dir is not None else sorted((ROOT / "results").glob("cheetah-cpu*"))
    if dirs and "committed" in args.workloads:
        results.append(workload(f"committed runs ({', '.join(d.name for d in dirs)})", dirs, args.reps, args.seed))
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps({"reps": args.reps, "results": results}, indent=1) + "\n")


if __name__ == "__main__":
    main()
