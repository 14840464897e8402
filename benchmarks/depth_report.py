"""The depth probe's report: does more of the pre-trained LM close LPDT's gap to Prompt-DT, widen it, or leave it?

    .venv/bin/python benchmarks/depth_report.py [--runs-dir results] [--plots docs/img/depth-probe] \
        [--md results/depth-probe/report.md] [--json results/depth-probe/report.json]

Reads the cells of ``configs/sweeps/cheetah_depth_cpu.yaml`` (LPDT-Classifier with SmolLM2-135M's first 2, 8
and all 30 layers, LoRA; the random-init control at 8 layers) and round two's Prompt-DT cells on Cheetah-dir
(``configs/sweeps/cheetah_cpu_r2.yaml``), each ratio apart, from their run folders under ``--runs-dir``/<sweep
name>/ (``results``: the committed small files). Per point, over training seeds: the return at the study's
target 700 (``eval/last.json``) and at 1500 (``last_target1500.json``), mean ± std and a 95% percentile
bootstrap CI (lpdt.report.stats, the report's own), the final training action MSE (the mean of the logged
``action_mse`` over the last 10 % of steps) and the seconds per training step (the run's logged throughput,
:func:`lpdt.sweep.measured_seconds`; the machine and load it ran under). Cells that have not run are
listed, not guessed. The plots: return
against the number of pre-trained layers beside Prompt-DT's band (its CI) and the random-init control; the
training loss and the step time against depth, the control beside them.

Why a script and not ``lpdt report``: the report groups runs into cells by config; the depth axis is one key
of those configs (``model.backbone.n_layers_keep``), and a curve over it with a baseline band is particular
to this question.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

from lpdt.report.load import load_run  # noqa: E402
from lpdt.report.stats import bootstrap_ci, mean_std  # noqa: E402
from lpdt.sweep import cell_status, load_sweep, measured_seconds  # noqa: E402

FULL_DEPTH = 30
"""SmolLM2-135M's layer count: ``n_layers_keep: null`` keeps them all."""
RATIOS = (1.0, 0.1)


def _point(runs: list[Any], runs1500: list[Any]) -> dict[str, Any]:
    scores = [r.score for r in runs]
    m, s = mean_std(scores)
    lo, hi = bootstrap_ci(scores)
    out: dict[str, Any] = {"seeds": sorted(r.cfg.train.seed for r in runs), "return": m, "std": s, "ci": [lo, hi],
                           "scores": scores}
    if runs1500:
        m15, s15 = mean_std([r.score for r in runs1500])
        out.update({"return_1500": m15, "std_1500": s15, "seeds_1500": len(runs1500)})
    losses, sps = [], []
    for r in runs:
        steps = r.cfg.train.steps
        tail = [float(x["action_mse"]) for x in r.metrics
                if isinstance(x.get("action_mse"), (int, float)) and x["step"] > 0.9 * steps]
        if tail:
            losses.append(sum(tail) / len(tail))
        if (m := measured_seconds(r.path)) is not None:  # the sweep's own reading of the logged throughput
            sps.append(m[0])
    if losses:
        out["action_mse"], out["action_mse_std"] = mean_std(losses)
    if sps:
        out["s_per_step"] = sum(sps) / len(sps)
    return out


def collect(runs_dir: str | None) -> dict[str, Any]:
    """Every point of the probe: ``{"points": [...], "missing": [run folders not evaluated]}``."""
    over = [f"runs_dir={runs_dir}"] if runs_dir else []
    sweeps = ROOT / "configs" / "sweeps"
    cells = list(load_sweep(sweeps / "cheetah_depth_cpu.yaml", over).cells)
    cells += [c for c in load_sweep(sweeps / "cheetah_cpu_r2.yaml", over).cells
              if c.method == "prompt-dt" and c.config.family == "cheetah_dir"]
    groups: dict[tuple[str, float], dict[str, Any]] = {}
    missing = []
    for c in cells:
        g = groups.setdefault((c.method, c.config.train.ratio), {"runs": [], "runs1500": [], "cfg": c.config})
        state, why = cell_status(c)  # a folder of another config (a stale study) is not this cell
        if state != "done":
            missing.append(str(c.run_dir) + (f" ({why})" if why else ""))
            continue
        g["runs"].append(load_run(c.run_dir)[0])
        if (c.run_dir / "eval" / "last_target1500.json").is_file():
            g["runs1500"].append(load_run(c.run_dir, "last_target1500")[0])
    points = []
    for (method, ratio), g in groups.items():
        if not g["runs"]:
            continue
        bb = g["cfg"].model.backbone
        depth = None if bb.kind != "pretrained" else (bb.n_layers_keep or FULL_DEPTH)
        points.append({"method": method, "ratio": ratio, "layers": depth, "init": bb.init if depth else None,
                       **_point(g["runs"], g["runs1500"])})
    points.sort(key=lambda p: (-p["ratio"], p["layers"] or 0, p["method"]))
    return {"points": points, "missing": missing}


def markdown(rep: dict[str, Any]) -> str:
    """The table; a one-seed value is written bare ("840.6 (one seed)"): a std of 0 and a CI of one point would
    read as a spread measured, not as no spread measurable."""
    lines = ["| ratio | method | SmolLM2 layers | seeds | return, target 700 (mean ± std [95% CI]) | target 1500 "
             "| final action MSE | s / step |", "|---|---|---:|---|---|---|---|---:|"]
    for p in rep["points"]:
        one = len(p["seeds"]) == 1
        ret = (f"{p['return']:.1f} (one seed)" if one
               else f"{p['return']:.1f} ± {p['std']:.1f} [{p['ci'][0]:.1f}, {p['ci'][1]:.1f}]")
        r15 = "–" if "return_1500" not in p else (
            f"{p['return_1500']:.1f}" if p["seeds_1500"] == 1 else f"{p['return_1500']:.1f} ± {p['std_1500']:.1f}")
        mse = "–" if "action_mse" not in p else (
            f"{p['action_mse']:.4f}" if one else f"{p['action_mse']:.4f} ± {p['action_mse_std']:.4f}")
        sps = f"{p['s_per_step']:.2f}" if "s_per_step" in p else "–"
        layers = "–" if p["layers"] is None else str(p["layers"])
        seeds = f"{len(p['seeds'])} ({', '.join(map(str, p['seeds']))})"
        lines.append(f"| {p['ratio']:g} | {p['method']} | {layers} | {seeds} | {ret} | {r15} | {mse} | {sps} |")
    lines.append("")
    lines.append(f"Cells not run yet: {len(rep['missing'])}" + (" (" + ", ".join(Path(m).name for m in rep["missing"])
                                                              + ")" if rep["missing"] else ""))
    return "\n".join(lines) + "\n"


def plots(rep: dict[str, Any], out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out.mkdir(parents=True, exist_ok=True)
    pts = rep["points"]
    written = []
    fig, axes = plt.subplots(1, len(RATIOS), figsize=(5.2 * len(RATIOS), 3.8), sharey=False)
    for ax, ratio in zip(axes, RATIOS, strict=True):
        mine = [p for p in pts if p["ratio"] == ratio]
        base = next((p for p in mine if p["method"] == "prompt-dt"), None)
        if base is not None:
            ax.axhspan(base["ci"][0], base["ci"][1], color="0.85",
                       label=f"Prompt-DT 95% CI ({len(base['seeds'])} seeds)")
            ax.axhline(base["return"], color="0.5", lw=1)
        curve = sorted((p for p in mine if p["method"].startswith("lpdt-classifier")), key=lambda p: p["layers"])
        if curve:
            x = [p["layers"] for p in curve]
            y = [p["return"] for p in curve]
            err = [[p["return"] - p["ci"][0] for p in curve], [p["ci"][1] - p["return"] for p in curve]]
            ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label="LPDT-Classifier (pre-trained, LoRA)")
            for p in curve:
                ax.scatter([p["layers"]] * len(p["scores"]), p["scores"], s=10, color="C0", alpha=0.4)
        ctrl = [p for p in mine if p["method"].startswith("random-init")]
        for p in ctrl:
            ax.errorbar([p["layers"]], [p["return"]], yerr=[[p["return"] - p["ci"][0]], [p["ci"][1] - p["return"]]],
                        marker="s", color="C3", capsize=3, ls="none", label=f"random-init, {p['layers']} layers")
        ax.set_xscale("log")
        ax.set_xlim(1.6, 38)
        ax.set_xticks([2, 8, 30], ["2", "8", "30"])
        ax.minorticks_off()
        ax.margins(y=0.25)
        ax.set_xlabel("pre-trained SmolLM2 layers")
        ax.set_ylabel("return on the test tasks (target 700)")
        ax.set_title(f"Cheetah-dir, data ratio {ratio:g}")
        ax.legend(fontsize=7, loc="best")
    fig.tight_layout()
    p = out / "return_vs_depth.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    written.append(p)
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.6))
    for ratio, style in zip(RATIOS, ("-o", "--s"), strict=True):
        curve = sorted((q for q in pts if q["ratio"] == ratio and q["method"].startswith("lpdt-classifier")),
                       key=lambda q: q["layers"])
        if curve and all("action_mse" in q for q in curve):
            a1.plot([q["layers"] for q in curve], [q["action_mse"] for q in curve], style, label=f"ratio {ratio:g}")
        if curve and all("s_per_step" in q for q in curve):
            a2.plot([q["layers"] for q in curve], [q["s_per_step"] for q in curve], style, label=f"ratio {ratio:g}")
        for q in (q for q in pts if q["ratio"] == ratio and q["method"].startswith("random-init")):
            for ax, key in ((a1, "action_mse"), (a2, "s_per_step")):  # the control beside the curve, as above
                if key in q:
                    ax.plot([q["layers"]], [q[key]], "s", color="C3", fillstyle="full" if ratio == 1.0 else "none",
                            label=f"random-init, {q['layers']} layers, ratio {ratio:g}")
    for ax, lab in ((a1, "final training action MSE"), (a2, "seconds per training step (logged)")):
        ax.set_xscale("log")
        ax.set_xlim(1.6, 38)
        ax.set_xticks([2, 8, 30], ["2", "8", "30"])
        ax.minorticks_off()
        ax.set_xlabel("pre-trained SmolLM2 layers")
        ax.set_ylabel(lab)
        ax.legend(fontsize=8)
    fig.tight_layout()
    p = out / "loss_and_step_time_vs_depth.png"
    fig.savefig(p, dpi=110)
    plt.close(fig)
    written.append(p)
    return written


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--runs-dir", default=str(ROOT / "results"),
                    help="where the sweeps' run folders are (default: the repository's results/)")
    ap.add_argument("--plots", type=Path, help="write the PNG plots into this folder")
    ap.add_argument("--md", type=Path, help="write the markdown table here (default: print it)")
    ap.add_argument("--json", type=Path, help="write the points as JSON here")
    args = ap.parse_args(argv)
    rep = collect(args.runs_dir)
    text = markdown(rep)
    if args.md:
        args.md.parent.mkdir(parents=True, exist_ok=True)
        args.md.write_text(text)
    else:
        print(text, end="")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(rep, indent=1) + "\n")
    if args.plots:
        for p in plots(rep, args.plots):
            print(f"plot: {p}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
