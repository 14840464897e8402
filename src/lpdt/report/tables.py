"""Report tables in markdown or LaTeX: every cell, the paper's Table 1 and Table 3, aggregates, compute.

Table 1: families as columns, methods as rows, full data (ratio 1.0), one table per data quality.
Table 3: data ratios as columns, methods as rows, one table per family and quality. In both, each
column's best mean is bold and the second best underlined (markdown ``**…**`` and ``<u>…</u>``,
LaTeX ``\\textbf`` and ``\\underline``); ties share a mark. Entries read ``mean ± std [95 % CI]``
over training seeds; ``†`` marks a cell with fewer than three training seeds, ``‡`` one whose runs' own metrics
speak against their result (the method's caveats, e.g. CORRO's encoder at chance; named in the notes).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

from lpdt.report.aggregate import Aggregates, setting_name
from lpdt.report.cells import Cell
from lpdt.report.compute import ComputeRow, fmt_duration
from lpdt.report.paper import PAPER_COLUMNS, PAPER_MARKS, PAPER_ROWS, PAPER_TABLE1, PAPER_TABLE1_SOURCE
from lpdt.report.stats import MIN_SEEDS

FAMILY_ORDER = ("cheetah_dir", "cheetah_vel", "ant_dir", "point_robot", "reach")
"""Column order of the paper's tables; other families follow alphabetically."""
FEW = "†"
FEW_NOTE = f"{FEW} fewer than {MIN_SEEDS} training seeds: the std and CI are not reliable."
CAVEAT = "‡"
CAVEAT_NOTE = f"{CAVEAT} some of the cell's runs have a caveat from their own metrics (below)"


@dataclass
class Entry:
    """One table entry: text, or a statistic ``mean ± std [lo, hi]`` (``std``/``ci`` optional)."""

    text: str = ""
    mean: float | None = None
    std: float | None = None
    ci: tuple[float, float] | None = None
    few: bool = False
    mark: str = ""
    """``best``, ``second`` or empty."""
    caveat: str = ""
    """The cell's caveat line (:meth:`Cell.caveat_note`); non-empty marks the entry ``‡``."""


@dataclass
class Table:
    """A titled table with notes under it."""

    title: str
    header: list[str]
    rows: list[list[Entry]]
    notes: list[str] = field(default_factory=list)


def family_key(name: str) -> tuple[int, str]:
    return (FAMILY_ORDER.index(name), "") if name in FAMILY_ORDER else (len(FAMILY_ORDER), name)


def method_key(cells: Sequence[Cell], label: str) -> tuple[int, str]:
    """Prompt-DT rows first (as in the paper), then alphabetical."""
    base = any(c.baseline for c in cells if c.label == label)
    return (0 if base else 1, label)


def mark_best(entries: Sequence[Entry]) -> None:
    """Mark the highest mean ``best`` and the next distinct one ``second`` (ties share a mark)."""
    vals = sorted({e.mean for e in entries if e.mean is not None}, reverse=True)
    for e in entries:
        if e.mean is not None and vals and e.mean == vals[0]:
            e.mark = "best"
        elif e.mean is not None and len(vals) > 1 and e.mean == vals[1]:
            e.mark = "second"


def stat(c: Cell, ci: bool = True) -> Entry:
    return Entry(mean=c.mean, std=c.std, ci=c.ci if ci else None, few=c.few_seeds, caveat=c.caveat_note())


def caveat_notes(rows: Sequence[Sequence[Entry]]) -> list[str]:
    """:data:`CAVEAT_NOTE` and each marked cell's line, for the notes under a table ([] when none is marked)."""
    lines = list(dict.fromkeys(e.caveat for row in rows for e in row if e.caveat))
    return [CAVEAT_NOTE + ":", *lines] if lines else []


def _grid(title: str, corner: str, rows: list[str], cols: list[str], get: dict[tuple[str, str], Cell],
          col_name: dict[str, str] | None = None) -> Table:
    body = [[Entry(text=r)] + [stat(get[(r, c)]) if (r, c) in get else Entry(text="–") for c in cols] for r in rows]
    for j in range(1, len(cols) + 1):
        mark_best([row[j] for row in body])
    t = Table(title, [corner] + [(col_name or {}).get(c, c) for c in cols], body)
    if any(e.few for row in body for e in row):
        t.notes.append(FEW_NOTE)
    t.notes += caveat_notes(body)
    return t


def table1(cells: Sequence[Cell]) -> list[Table]:
    """Paper Table 1: methods × families on the full data (ratio 1.0), one table per data quality."""
    out = []
    for q in sorted({c.quality for c in cells}):
        cs = [c for c in cells if c.quality == q and c.ratio == 1.0]
        if not cs:
            continue
        fams = sorted({c.family for c in cs}, key=family_key)
        labels = sorted({c.label for c in cs}, key=lambda m: method_key(cs, m))
        out.append(_grid(f"Table 1: return on the test tasks ({q} data, ratio 1.0)", "method", labels, fams,
                         {(c.label, c.family): c for c in cs}))
    return out


def paper_table1(cells: Sequence[Cell]) -> Table | None:
    """The paper's own Table 1, whole: every row in its order, every column under its name, its own highlights
    (:data:`~lpdt.report.paper.PAPER_MARKS`), for reading beside ours (:func:`table1_paper_order`). None when no
    method of ours is in the paper."""
    if not any(c.label in PAPER_TABLE1 for c in cells):
        return None
    body = [[Entry(text=name)] + [Entry(mean=PAPER_TABLE1[m][f][0], std=PAPER_TABLE1[m][f][1],
                                        mark=PAPER_MARKS.get((m, f), "")) if f in PAPER_TABLE1[m] else Entry(text="–")
                                  for f in PAPER_COLUMNS] for m, name in PAPER_ROWS.items()]
    ours = {c.label for c in cells if c.ratio == 1.0}
    notes = [f"from {PAPER_TABLE1_SOURCE}; mean ± std, no CI; best and second best as the paper marks them. Their "
             "data (SAC replay buffers, the paper's budgets) are not ours: compare rankings, not values."]
    left = [PAPER_ROWS[m] for m in PAPER_ROWS if m not in ours]
    if left:
        notes.append(f"paper rows not in our table: {', '.join(left)}")
    return Table("Table 1 as published (the paper's numbers)", ["Method", *PAPER_COLUMNS.values()], body, notes)


def table1_paper_order(cells: Sequence[Cell]) -> list[Table]:
    """Our Table 1 in the paper's shape: its rows in the paper's order under the paper's names (then any method of
    ours the paper lacks), its columns under the paper's names, best and second marked among our rows; one table
    per data quality, full data."""
    out = []
    for q in sorted({c.quality for c in cells}):
        cs = [c for c in cells if c.quality == q and c.ratio == 1.0]
        if not cs:
            continue
        labels = [m for m in PAPER_ROWS if any(c.label == m for c in cs)]
        labels += sorted({c.label for c in cs} - set(labels), key=lambda m: method_key(cs, m))
        fams = [f for f in PAPER_COLUMNS if any(c.family == f for c in cs)]
        fams += sorted({c.family for c in cs} - set(fams), key=family_key)
        t = _grid(f"Table 1, ours in the paper's shape ({q} data, ratio 1.0)", "Method", labels, fams,
                  {(c.label, c.family): c for c in cs}, PAPER_COLUMNS)
        for row in t.rows:
            row[0] = Entry(text=PAPER_ROWS.get(row[0].text, row[0].text))
        out.append(t)
    return out


def table3(cells: Sequence[Cell]) -> list[Table]:
    """Paper Table 3: methods × data ratios, one table per family and quality (families with one ratio too)."""
    out = []
    for fam in sorted({c.family for c in cells}, key=family_key):
        for q in sorted({c.quality for c in cells if c.family == fam}):
            cs = [c for c in cells if c.family == fam and c.quality == q]
            ratios = sorted({c.ratio for c in cs}, reverse=True)
            labels = sorted({c.label for c in cs}, key=lambda m: method_key(cs, m))
            cols = [f"{r:g}" for r in ratios]
            out.append(_grid(f"Table 3: return by data ratio ({fam}, {q} data)", "method", labels, cols,
                             {(c.label, f"{c.ratio:g}"): c for c in cs}, {c: f"ratio {c}" for c in cols}))
    return out


def training_setting(c: Cell) -> str:
    """The learning rate (and the LM side's where it differs), warm-up and steps a cell's runs trained with: the
    setting ``lpdt tune`` picks, shown on every row (runs of one cell share them); and ``bf16`` where its runs'
    steps ran in bf16 (run.json's ``amp``; ``bf16/fp32`` where its seeds differ: ``train.amp=fast`` on machines
    of two kinds)."""
    t = c.runs[0].cfg.train
    lr = f"{t.lr:g}" + (f" (LM {t.lm_lr:g})" if t.lm_lr is not None and t.lm_lr != t.lr else "")
    amps = {"bf16" if r.amp == "bf16" or (not r.amp and r.cfg.train.amp == "bf16") else "fp32" for r in c.runs}
    prec = "" if amps == {"fp32"} else ", bf16" if amps == {"bf16"} else ", bf16/fp32"
    return f"{lr}, {t.warmup_steps:,}, {t.steps:,}{prec}"


def cells_table(cells: Sequence[Cell]) -> Table:
    """Every cell: its setting, seeds, return mean ± std [95 % CI] and normalised score."""
    rows, notes = [], []
    for c in sorted(cells, key=lambda c: (family_key(c.family), c.quality, -c.ratio, method_key(cells, c.label))):
        norm = (Entry(mean=c.norm_mean, std=c.norm_std, ci=c.norm_ci, few=c.few_seeds)
                if c.norm_mean is not None else Entry(text="n/a"))
        rows.append([Entry(text=c.label), Entry(text=c.family), Entry(text=f"{c.quality}, {c.ratio:g}"),
                     Entry(text=training_setting(c)), Entry(text=f"{c.n} ({', '.join(map(str, c.seeds))})"), stat(c),
                     norm])
        notes += [f"{c.label} on {c.family} ({c.quality}, {c.ratio:g}): {n}" for n in c.notes]
        if c.caveats:
            notes.append(f"{CAVEAT} {c.caveat_note()}")
        if c.norm_note:
            notes.append(f"{c.label} on {c.family} ({c.quality}, {c.ratio:g}): {c.norm_note}")
    t = Table("Runs by cell (runs equal but for the training seed)",
              ["method", "family", "data, ratio", "lr, warm-up, steps[, precision]", "seeds",
               "return (mean ± std [95% CI])", "normalised (0 random, 100 expert)"], rows, notes)
    t.notes.insert(0, "mean ± std (ddof=0) over training seeds of each run's mean return over test tasks (itself a "
                      "mean over eval episodes and eval seeds); [95% CI]: percentile bootstrap over training seeds.")
    return t


def aggregates_table(agg: Aggregates, ratio: float | None = None) -> Table:
    """IQM and mean normalised score with 95 % stratified bootstrap CIs; P(improvement over Prompt-DT).

    ``ratio``: only the settings of that data ratio (Table 1's aggregates: 1.0).
    """
    rows = []
    keep = [r for r in agg.rows if ratio is None or r.setting.endswith(f"ratio {ratio:g}")]
    for r in sorted(keep, key=lambda r: (r.setting, r.method != agg.baseline.get(r.setting), r.method)):
        poi = Entry(text="(baseline)" if r.method == agg.baseline.get(r.setting) else "n/a") if r.poi is None \
            else Entry(mean=r.poi, ci=r.poi_ci)
        rows.append([Entry(text=r.method), Entry(text=r.setting), Entry(text=f"{len(r.families)} / {r.n_runs}"),
                     Entry(mean=r.iqm, ci=r.iqm_ci), Entry(mean=r.mean, ci=r.mean_ci), poi])
    notes = ["normalised score per task: 0 = uniform random policy, 100 = the expert data; per family the mean over "
             "its test tasks. 95% CIs: rliable's stratified bootstrap over training seeds within each family. "
             "P(improvement): probability that a run of the method beats a Prompt-DT run, per family (Mann-Whitney), "
             "averaged over the families both have.", *agg.notes]
    return Table("Aggregates over families and seeds (rliable)",
                 ["method", "setting", "families / runs", "IQM [95% CI]", "mean [95% CI]",
                  "P(> Prompt-DT) [95% CI]"], rows, notes)


def compute_table(rows: Sequence[ComputeRow]) -> Table:
    """The paper's Table 7: trainable transformer parameters, training time to a target, inference time."""
    body, notes = [], []
    for r in rows:
        if r.transformer_trainable is None:
            params = "n/a"
        elif not r.has_transformer and r.trainable is not None:  # CORRO / CSRO: encoder + actor-critic
            params = f"none ({r.trainable / 1e6:.2f}M encoder + actor-critic)"
        else:
            params = f"{r.transformer_trainable / 1e6:.2f}M"
        tgt = "" if r.target is None else f" (target {r.target:.2f}, {r.reached}/{r.n} seeds)"
        train = fmt_duration(r.train_s) + (tgt if r.train_s is not None else f": {r.train_note}")
        infer = "n/a" if r.inference_s is None else f"{r.inference_s:.2f}s ({r.inference_batch})"
        body.append([Entry(text=r.method), Entry(text=f"{r.family}, {r.setting}"), Entry(text=params),
                     Entry(text=train), Entry(text=infer), Entry(text=f"{r.train_device} / {r.eval_device}")])
        if r.transformer_trainable is None:
            notes.append(f"{r.method} on {r.family} ({r.setting}): no params.json (trained before parameter counts "
                         "were recorded)")
    notes.insert(0, "training time: wall time of the training steps until the first eval-during-training return at "
                    "or above the target (default: Prompt-DT's final score there), mean over the seeds that reached "
                    "it (Meta-DT: its world-model stage included; CORRO: its CVAE and encoder stages); inference: "
                    "one batched rollout of every test "
                    "task x eval episodes, mean over seeds (Meta-DT: its test-time prompt choice included).")
    return Table("Compute (paper Table 7)", ["method", "family, setting", "transformer trainable params",
                                             "training time to target", "inference time", "device (train / eval)"],
                 body, notes)


def methods_table(cells: Sequence[Cell]) -> Table:
    """What each method label stands for (backbone, LM, fine-tuning, regulariser, variant)."""
    seen: dict[str, Cell] = {}
    for c in cells:
        seen.setdefault(c.label, c)
    rows = []
    for label, c in sorted(seen.items(), key=lambda kv: method_key(cells, kv[0])):
        m, bb = c.runs[0].cfg.model, c.runs[0].cfg.model.backbone
        heads = f"{bb.n_head} head{'s' if bb.n_head != 1 else ''}"
        what = (f"scratch GPT-2 ({bb.n_layer} layers, {heads}, {bb.hidden} wide)" if bb.kind == "scratch"
                else f"{bb.lm}{'' if bb.n_layers_keep is None else f' (first {bb.n_layers_keep} layers)'}, "
                     f"{bb.init} init, {bb.finetune}")
        rows.append([Entry(text=label), Entry(text=what), Entry(text=m.reg), Entry(text=m.variant)])
    return Table("Methods", ["method", "backbone", "prompt regulariser", "variant"], rows)


# --------------------------------------------------------------------------- rendering

def _num(x: float) -> str:
    return f"{x:.2f}"


def _md_entry(e: Entry) -> str:
    if e.mean is None:
        return e.text.replace("|", "\\|")
    s = _num(e.mean) + (f" ± {_num(e.std)}" if e.std is not None else "")
    s = {"best": f"**{s}**", "second": f"<u>{s}</u>"}.get(e.mark, s)
    if e.ci is not None:
        s += f" [{_num(e.ci[0])}, {_num(e.ci[1])}]"
    return s + (FEW if e.few else "") + (CAVEAT if e.caveat else "")


def markdown(tables: Sequence[Table]) -> str:
    """Markdown: a bold title line, the table, then its notes as a list."""
    parts = []
    for t in tables:
        lines = [f"**{t.title}**", "", "| " + " | ".join(t.header) + " |", "|" + "---|" * len(t.header)]
        lines += ["| " + " | ".join(_md_entry(e) for e in row) + " |" for row in t.rows]
        if t.notes:
            lines += [""] + [f"- {n}" for n in t.notes]
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


def latex_escape(s: str) -> str:
    """Escape LaTeX's special characters in plain text."""
    rep = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_", "{": r"\{",
           "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}", FEW: r"$^\dagger$",
           CAVEAT: r"$^\ddagger$", "±": r"$\pm$",
           "–": "--", "≥": r"$\geq$"}
    return "".join(rep.get(ch, ch) for ch in s)


def _tex_entry(e: Entry) -> str:
    if e.mean is None:
        return latex_escape(e.text)
    s = _num(e.mean) + (f" $\\pm$ {_num(e.std)}" if e.std is not None else "")
    s = {"best": f"\\textbf{{{s}}}", "second": f"\\underline{{{s}}}"}.get(e.mark, s)
    if e.ci is not None:
        s += f" {{\\scriptsize [{_num(e.ci[0])}, {_num(e.ci[1])}]}}"
    return s + ("$^\\dagger$" if e.few else "") + ("$^\\ddagger$" if e.caveat else "")


def latex(tables: Sequence[Table]) -> str:
    """LaTeX: one booktabs ``tabular`` per table, title and notes as comments (``%``)."""
    parts = []
    for t in tables:
        lines = [f"% {t.title}", r"\begin{tabular}{l" + "c" * (len(t.header) - 1) + "}", r"\toprule",
                 " & ".join(latex_escape(h) for h in t.header) + r" \\", r"\midrule"]
        lines += [" & ".join(_tex_entry(e) for e in row) + r" \\" for row in t.rows]
        lines += [r"\bottomrule", r"\end{tabular}"] + [f"% {n}" for n in t.notes]
        parts.append("\n".join(lines))
    return "\n\n".join(parts) + "\n"


__all__ = ["Entry", "Table", "table1", "paper_table1", "table3", "cells_table", "aggregates_table", "compute_table",
           "methods_table", "markdown", "latex", "mark_best", "setting_name"]
