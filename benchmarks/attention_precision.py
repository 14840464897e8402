"""LPDT's bf16 training step with its attention in bf16 or float32, side by side (``train.amp_attention``).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/attention_precision.py [--models lpdt-l2,prompt-dt] \
        [--reps 5] [--steps 3] [--json results/roofline/attention_precision.json] [--smoke]

For each model of ``benchmarks/roofline.py`` (the Cheetah study's round-two cells, synthetic Cheetah-dir-shaped
data, one torch thread) three builds from one seed train in turn, ``--steps`` steps per round, ``--reps`` rounds
interleaved so load drift hits them alike: ``fp32`` (``train.amp=none``), ``bf16`` (``train.amp=bf16``, attention
in bf16 as autocast runs it) and ``bf16+fp32attn`` (``train.amp_attention=fp32``). Reported: the median seconds
per step, the ratios, the self-CPU share of the attention kernels (forward and backward) in one profiled step of
each bf16 build (``torch.profiler``), and the first step's loss of each (one batch, one seed: how far each
precision moves it). Needs a CPU with avx512_bf16 or amx_bf16 (elsewhere bf16 is emulated, ~20x slower).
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
from torch.profiler import ProfilerActivity, profile  # noqa: E402

from lpdt.config import replace  # noqa: E402
from lpdt.utils import atomic_write_json, cpu_has_fast_bf16  # noqa: E402

BUILDS = {"fp32": ("none", "autocast"), "bf16": ("bf16", "autocast"), "bf16+fp32attn": ("bf16", "fp32")}


def attention_share(sampler: Any, update: Any) -> float:
    """Self-CPU share of the attention kernels (names with ``scaled_dot_product`` / ``flash_attention``) in one
    profiled step."""
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        update(sampler.sample_torch("cpu"))
    ev = prof.key_averages()
    total = sum(e.self_cpu_time_total for e in ev)
    att = sum(e.self_cpu_time_total for e in ev if "scaled_dot_product" in e.key or "flash_attention" in e.key)
    return att / total if total else 0.0


def measure(name: str, reps: int, steps: int, smoke: bool) -> dict[str, Any]:
    runs = {}
    for label, (amp, attn) in BUILDS.items():
        cfg = replace(cell_config(name, amp, smoke), **{"train.amp_attention": attn})
        sampler, update = build(cfg)  # seeded: the three start from the same weights and draw the same batches
        parts = update(sampler.sample_torch("cpu"))[0]
        runs[label] = {"sampler": sampler, "update": update, "first_loss": float(parts["loss"])}
    secs: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(reps):
        for label, r in runs.items():
            batches = [r["sampler"].sample_torch("cpu") for _ in range(steps)]
            tic = time.perf_counter()
            for b in batches:
                r["update"](b)
            secs[label].append((time.perf_counter() - tic) / steps)
    med = {k: statistics.median(v) for k, v in secs.items()}
    return {"model": name, "s_per_step": med, "all_s": secs,
            "speedup_vs_fp32": {k: med["fp32"] / v for k, v in med.items()},
            "bf16_fp32attn_vs_bf16": med["bf16"] / med["bf16+fp32attn"],
            "attention_share": {k: attention_share(runs[k]["sampler"], runs[k]["update"]) for k in runs},
            "first_loss": {k: r["first_loss"] for k, r in runs.items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--models", default="lpdt-l2,prompt-dt")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--json", default="")
    ap.add_argument("--smoke", action="store_true", help="1 round of 1 step on a 1-layer slice (a quick check)")
    args = ap.parse_args()
    if not cpu_has_fast_bf16():
        sys.exit("this CPU has neither avx512_bf16 nor amx_bf16: bf16 is emulated here; nothing to compare")
    torch.set_num_threads(1)
    use_synthetic_data()
    reps, steps = (1, 1) if args.smoke else (args.reps, args.steps)
    load0 = os.getloadavg()
    rows = [measure(m, reps, steps, args.smoke) for m in args.models.split(",")]
    for r in rows:
        line = ", ".join(f"{k} {v:.3f} s (attention {r['attention_share'][k]:.0%}, loss {r['first_loss'][k]:.4f})"
                         for k, v in r["s_per_step"].items())
        print(f"{r['model']}: {line}; bf16+fp32attn is {r['bf16_fp32attn_vs_bf16']:.2f}x bf16")
    out = {"cpu": cpu_info(), "loadavg_before": load0, "loadavg_after": os.getloadavg(), "rows": rows,
           "command": " ".join(sys.argv)}
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(args.json, out)


if __name__ == "__main__":
    main()
