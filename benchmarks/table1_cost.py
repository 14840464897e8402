"""What a sweep's finished cells cost, per family and method, from their committed files.

Table 1 at CPU scale was run over many sessions, on several 2-core VMs, mostly two cells at a time: this
adds up what each finished cell of a sweep recorded — its training steps (the loop's ``steps_per_s``
windows), the stages before its main one (Meta-DT's world model, CORRO's CVAE and encoder), the return
checks during training (``eval_s``) and its final evaluation's rollouts (``timing.rollout_s``) — and prints
process-hours per family and method, as the cells ran (their machine, their load). Not counted: data
collection (docs/results.md gives each family's), the random-policy references (computed once per family
and cached), process start-up and model loading.

    .venv/bin/python benchmarks/table1_cost.py --sweep configs/sweeps/table1_cpu.yaml runs_dir=results \\
        --json results/table1-cpu/cost.json

The same numbers ``lpdt sweep --list`` draws its estimates from (``lpdt.sweep.measured_seconds``).
"""

from __future__ import annotations

import argparse
from collections import defaultdict
from pathlib import Path
from typing import Any

from lpdt.runs import read_metrics
from lpdt.sweep import cell_state, load_sweep, measured_seconds
from lpdt.utils import atomic_write_json


def cell_seconds(run: Path) -> dict[str, float] | None:
    """One finished run's cost in seconds by part (``train``, ``stages``, ``checks``, ``eval``); None when its
    log has no throughput records."""
    m = measured_seconds(run)
    if m is None:
        return None
    per_step, stages, ev, steps = m
    checks = sum(float(r["eval_s"]) for r in read_metrics(run / "metrics.jsonl")
                 if "eval_return" in r and isinstance(r.get("eval_s"), (int, float)))
    return {"train": per_step * steps, "stages": stages, "checks": checks, "eval": ev}


def sweep_costs(sweep_file: str, overrides: list[str]) -> dict[str, Any]:
    """Per (family, method): the done cells' count and their process-hours (total and per cell); the cells
    not done are counted, not costed."""
    sweep = load_sweep(sweep_file, overrides)
    parts: dict[tuple[str, str], list[dict[str, float]]] = defaultdict(list)
    left = 0
    for cell in sweep.cells:
        if cell_state(cell) != "done":
            left += 1
            continue
        s = cell_seconds(cell.run_dir)
        if s is not None:
            parts[(cell.config.family, cell.method)].append(s)
    rows = []
    for (fam, method), cells in sorted(parts.items()):
        tot = {k: sum(c[k] for c in cells) / 3600 for k in ("train", "stages", "checks", "eval")}
        hours = sum(tot.values())
        rows.append({"family": fam, "method": method, "cells": len(cells), "hours": hours,
                     "hours_per_cell": hours / len(cells), "parts_hours": tot})
    return {"sweep": sweep.name, "rows": rows, "cells_costed": sum(r["cells"] for r in rows), "cells_left": left,
            "total_hours": sum(r["hours"] for r in rows)}


def markdown(res: dict[str, Any]) -> str:
    """Families as columns, methods as rows: process-hours for all of a family's cells of the method (the
    hours per cell in brackets), with the column and row totals."""
    fams = sorted({r["family"] for r in res["rows"]})
    methods = sorted({r["method"] for r in res["rows"]})
    at = {(r["family"], r["method"]): r for r in res["rows"]}
    out = ["| method | " + " | ".join(fams) + " | all families |", "|---" * (len(fams) + 2) + "|"]
    for m in methods:
        cells = []
        for f in fams:
            r = at.get((f, m))
            cells.append(f"{r['hours']:.2f} ({r['hours_per_cell']:.2f} × {r['cells']})" if r else "–")
        total = sum(at[(f, m)]["hours"] for f in fams if (f, m) in at)
        out.append(f"| {m} | " + " | ".join(cells) + f" | {total:.2f} |")
    col = [sum(at[(f, m)]["hours"] for m in methods if (f, m) in at) for f in fams]
    out.append("| all methods | " + " | ".join(f"{c:.2f}" for c in col) + f" | {res['total_hours']:.2f} |")
    return "\n".join(out)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sweep", required=True, help="sweep file (configs/sweeps/*.yaml)")
    ap.add_argument("overrides", nargs="*", help="KEY=VALUE for the sweep (runs_dir=results: the committed runs)")
    ap.add_argument("--json", help="also write the numbers here (atomically)")
    args = ap.parse_args()
    res = sweep_costs(args.sweep, args.overrides)
    print(f"{res['sweep']}: {res['cells_costed']} finished cells, {res['total_hours']:.1f} process-hours "
          f"as they ran; {res['cells_left']} cell(s) not done")
    print(markdown(res))
    if args.json:
        atomic_write_json(args.json, res)


if __name__ == "__main__":
    main()
