"""Result tables: rows of ``mean ± std`` in markdown or LaTeX.

``lpdt report`` collects ``runs/*/eval/*.json``; runs that differ only in their
training seed (``..._s<seed>``) form one row, whose ± is the std over training
seeds; a row of a single run shows the std over its evaluation seeds.
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np


def collect_results(runs_dir: str | Path, checkpoint: str = "last") -> list[dict[str, Any]]:
    """Every saved evaluation ``runs_dir/*/eval/<checkpoint>.json``."""
    out = []
    for p in sorted(Path(runs_dir).glob(f"*/eval/{checkpoint}.json")):
        out.append(json.loads(p.read_text()))
    return out


def group_rows(results: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per run group (run name without its ``_s<seed>`` suffix)."""
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for r in results:
        groups[re.sub(r"_s\d+$", "", r["run"])].append(r)
    rows = []
    for name, rs in groups.items():
        if len(rs) > 1:
            means = [r["mean"] for r in rs]
            rows.append({"name": name, "family": rs[0]["family"], "mean": float(np.mean(means)),
                         "std": float(np.std(means)), "n": len(rs), "over": "train seeds"})
        else:
            r = rs[0]
            rows.append({"name": name, "family": r["family"], "mean": r["mean"], "std": r["std"],
                         "n": len(r["seeds"]), "over": "eval seeds"})
    return rows


def markdown_table(rows: list[dict[str, Any]], title: str = "method") -> str:
    """A markdown table: ``| method | family | return (mean ± std) | n |``."""
    lines = [f"| {title} | family | return (mean ± std) | n (over) |", "|---|---|---|---|"]
    for r in rows:
        lines.append(f"| {r['name']} | {r['family']} | {r['mean']:.2f} ± {r['std']:.2f} | {r['n']} ({r['over']}) |")
    return "\n".join(lines)


def latex_table(rows: list[dict[str, Any]], title: str = "Method") -> str:
    """The same rows as a LaTeX ``tabular`` (booktabs)."""
    lines = [r"\begin{tabular}{llr}", r"\toprule", f"{title} & Family & Return \\\\", r"\midrule"]
    for r in rows:
        name, fam = r["name"].replace("_", r"\_"), r["family"].replace("_", r"\_")
        lines.append(f"{name} & {fam} & ${r['mean']:.2f} \\pm {r['std']:.2f}$ \\\\")
    lines += [r"\bottomrule", r"\end{tabular}"]
    return "\n".join(lines)
