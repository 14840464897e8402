"""``torch.compile`` (inductor, CPU) on a training step: its compile time against a cell's budget, and its step.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/compile_step.py [--models lpdt-l2,prompt-dt] [--amp bf16] \
        [--attention fp32] [--reps 5] [--steps 3] [--cell-steps 20000] [--json results/roofline/compile_step.json]

For each model of ``benchmarks/roofline.py`` (the Cheetah study's round-two cells, synthetic Cheetah-dir-shaped data,
one torch thread), two builds from one seed: eager and ``train.compile=true`` (the learner's own
``torch.compile(model)``). The compiled build's first step is timed alone (tracing, inductor's C++ code generation
and compilation, and the step: what a fresh run pays once; a resumed one pays it again), then ``--reps`` rounds of
``--steps`` steps of both, interleaved. Reported: compile seconds, median seconds per step of each, the ratio, and
the break-even — the steps after which compiling has paid for itself — against ``--cell-steps`` (the budget study's
20,000). The sampler draws the same batch shapes every step (the round-two cells' fixed K, K*), so nothing recompiles.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

import torch  # noqa: E402
from roofline import build, cell_config, cpu_info, use_synthetic_data  # noqa: E402

from lpdt.config import replace  # noqa: E402
from lpdt.utils import atomic_write_json  # noqa: E402


def measure(name: str, amp: str, attention: str, reps: int, steps: int, cell_steps: int, smoke: bool) -> dict:
    base = replace(cell_config(name, amp, smoke), **{"train.amp_attention": attention})
    runs: dict[str, Any] = {}
    out: dict[str, Any] = {"model": name, "amp": amp, "attention": attention}
    for label, comp in (("eager", False), ("compiled", True)):
        sampler, update = build(replace(base, **{"train.compile": comp}))
        tic = time.perf_counter()
        update(sampler.sample_torch("cpu"))
        out[f"{label}_first_step_s"] = time.perf_counter() - tic
        update(sampler.sample_torch("cpu"))  # a second warm-up (the allocator, any guard)
        runs[label] = (sampler, update)
    secs: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(reps):
        for label, (sampler, update) in runs.items():
            batches = [sampler.sample_torch("cpu") for _ in range(steps)]
            tic = time.perf_counter()
            for b in batches:
                update(b)
            secs[label].append((time.perf_counter() - tic) / steps)
    med = {k: statistics.median(v) for k, v in secs.items()}
    compile_s = out["compiled_first_step_s"] - med["compiled"]
    gain = med["eager"] - med["compiled"]
    out.update(s_per_step=med, all_s=secs, speedup=med["eager"] / med["compiled"], compile_s=compile_s,
               break_even_steps=compile_s / gain if gain > 0 else None,
               cell_saving_s=cell_steps * gain - compile_s, cell_steps=cell_steps)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default="lpdt-l2,prompt-dt")
    ap.add_argument("--amp", default="bf16", choices=["bf16", "none"])
    ap.add_argument("--attention", default="fp32", choices=["fp32", "autocast"])
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--cell-steps", type=int, default=20000)
    ap.add_argument("--json", default="")
    ap.add_argument("--smoke", action="store_true", help="1 round of 1 step on a 1-layer slice")
    args = ap.parse_args()
    torch.set_num_threads(1)
    use_synthetic_data()
    reps, steps = (1, 1) if args.smoke else (args.reps, args.steps)
    load0 = os.getloadavg()
    rows = [measure(m, args.amp, args.attention, reps, steps, args.cell_steps, args.smoke)
            for m in args.models.split(",")]
    for r in rows:
        be = "never" if r["break_even_steps"] is None else f"{r['break_even_steps']:.0f} steps"
        print(f"{r['model']} ({r['amp']}, attention {r['attention']}): compile {r['compile_s']:.1f} s; eager "
              f"{r['s_per_step']['eager']:.3f} s, compiled {r['s_per_step']['compiled']:.3f} s a step "
              f"({r['speedup']:.2f}x); pays back after {be}; over {r['cell_steps']:,} steps saves "
              f"{r['cell_saving_s'] / 60:.1f} min")
    out = {"cpu": cpu_info(), "torch": torch.__version__, "loadavg_before": load0, "loadavg_after": os.getloadavg(),
           "rows": rows, "command": " ".join(sys.argv)}
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(args.json, out)


if __name__ == "__main__":
    main()
