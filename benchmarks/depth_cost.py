"""What an LPDT training step costs at each depth of SmolLM2, side by side: the depth probe's budget.

    .venv/bin/python benchmarks/depth_cost.py [--depths 2,8,30] [--threads 1,2] [--amp none,bf16] \
        [--steps 20] [--loss-steps 0] [--json results/depth-probe/step_cost.json]

The cell is the round-two study's LPDT-Classifier on Cheetah-dir (``configs/sweeps/cheetah_cpu_r2.yaml``:
expert data, ratio 1.0, seed 0, batch 8 x 2 tasks, LoRA r 64) with ``model.backbone.n_layers_keep`` set to
each depth (30 = all of SmolLM2-135M), on the real data (``data/cpu-study``). For every depth x torch
threads x ``train.amp`` (bf16 autocast on the CPU): seconds per training step (the learner's own update on
the run's sampler, after 3 warm-up steps; median of ``--steps`` timed one by one) and what a 2,000-step
cell would then cost. ``--loss-steps N`` also trains N steps from the same seed under each ``train.amp``
and reports the largest loss difference to fp32 (does bf16 give the same curve?). One process, nothing
else should run beside it for the numbers to mean what they say.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import torch  # noqa: E402

from lpdt.config import make_config, to_dict  # noqa: E402
from lpdt.learners import get_learner  # noqa: E402
from lpdt.sweep import load_sweep, select_cells  # noqa: E402
from lpdt.train import loop  # noqa: E402
from lpdt.utils import seed_everything  # noqa: E402


def study_cell(data_dir: str, depth: int, amp: str, smoke: bool):
    only = "sweep.only=family=cheetah_dir,train.ratio=1.0,train.seed=0,method=lpdt-classifier"
    (cell,) = select_cells(load_sweep(ROOT / "configs" / "sweeps" / "cheetah_cpu_r2.yaml", [only]))
    over = [f"data_dir={data_dir}", f"model.backbone.n_layers_keep={depth}", f"train.amp={amp}", "device=cpu"]
    if smoke:
        over += ["train.batch_per_task=1"]
    return make_config(base=to_dict(cell.config), overrides=over)


def build(cfg):
    learner = get_learner(cfg)
    cfg = learner.resolve(cfg)
    seed_everything(cfg.train.seed)
    sampler, info = loop.make_sampler(cfg)
    model = learner.build_model(cfg, info).train()
    opt = learner.make_optimizer(model, cfg)
    return sampler, learner.make_update(cfg, model, opt, torch.device("cpu"))


def step_seconds(cfg, steps: int) -> float:
    sampler, update = build(cfg)
    for _ in range(3):
        update(sampler.sample_torch("cpu"))
    times = []
    for _ in range(steps):
        tic = time.perf_counter()
        update(sampler.sample_torch("cpu"))
        times.append(time.perf_counter() - tic)
    return statistics.median(times)


def losses(cfg, n: int) -> list[float]:
    sampler, update = build(cfg)
    out = []
    for _ in range(n):
        parts, _ = update(sampler.sample_torch("cpu"))
        out.append(float(parts["loss"]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", default=str(ROOT / "data" / "cpu-study"))
    ap.add_argument("--depths", default="2,8,30")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--amp", default="none,bf16")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--loss-steps", type=int, default=0)
    ap.add_argument("--cell-steps", type=int, default=2000, help="steps of a study cell, for its cost")
    ap.add_argument("--smoke", action="store_true", help="batch 1 per task (a quick check that it runs)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    rows = []
    for depth in [int(d) for d in args.depths.split(",")]:
        for threads in [int(t) for t in args.threads.split(",")]:
            torch.set_num_threads(threads)
            for amp in args.amp.split(","):
                s = step_seconds(study_cell(args.data, depth, amp, args.smoke), args.steps)
                row = {"depth": depth, "threads": threads, "amp": amp, "step_s": s,
                       "cell_train_h": s * args.cell_steps / 3600}
                rows.append(row)
                print(json.dumps(row), flush=True)
        if args.loss_steps:
            torch.set_num_threads(1)
            ref = losses(study_cell(args.data, depth, "none", args.smoke), args.loss_steps)
            for amp in [a for a in args.amp.split(",") if a != "none"]:
                got = losses(study_cell(args.data, depth, amp, args.smoke), args.loss_steps)
                diff = max(abs(a - b) for a, b in zip(ref, got, strict=True))
                rows.append({"depth": depth, "amp": amp, "loss_steps": args.loss_steps, "max_abs_loss_diff": diff,
                             "final_loss_fp32": ref[-1], f"final_loss_{amp}": got[-1]})
                print(json.dumps(rows[-1]), flush=True)
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"steps": args.steps, "rows": rows}, indent=1) + "\n")


if __name__ == "__main__":
    main()
