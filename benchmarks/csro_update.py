"""CSRO's update before and after the lean step, side by side in one process (interleaved repeats).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/csro_update.py [--presets point_robot,cheetah_vel] \
        [--threads 1,2] [--reps 5] [--updates 3] [--json results/csro-update/csro_update.json] [--smoke]

For each preset (``configs/cpu/<family>_csro.yaml``: Point-robot — plain SAC, a context of 1,024 transitions per
task; Cheetah-vel — BRAC with 3 dual steps, a context of 100) and torch thread count, the seconds of one update
(median over ``--reps`` rounds of ``--updates`` updates, the three variants in turn within each round, so that
load drift hits them alike) of:

- ``before`` — the step as first written (``make_update(lean=False)``): a no-grad actor pass per dual step, two
  more for the actor's loss, CLUB's q with a graph;
- ``lean`` — one actor trunk pass per update, CLUB's q under no_grad (float32; the same losses to rounding:
  ``tests/learners/test_context_wiring.py``);
- ``lean+bf16`` — ``lean`` with ``train.amp=bf16``: the encoder and CLUB under bf16 autocast, the actor-critic in
  float32 (only where the CPU has avx512_bf16 or amx_bf16; elsewhere bf16 is emulated, ~20x slower).

The data are synthetic episodes of the family's shapes (a step's time depends on the shapes, not the values):
45 episodes per training task. The JSON records the CPU and the load average beside the numbers.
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
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from roofline import cpu_info  # noqa: E402

from lpdt.config import make_config, replace  # noqa: E402
from lpdt.data.storage import Episode  # noqa: E402
from lpdt.envs import get_family  # noqa: E402
from lpdt.registry import get_learner  # noqa: E402
from lpdt.train import loop  # noqa: E402
from lpdt.utils import atomic_write_json, cpu_has_fast_bf16  # noqa: E402


def synthetic(family: str, n_eps: int) -> dict[int, list[Episode]]:
    """``n_eps`` random episodes of the family's shapes for each of its tasks."""
    fam = get_family(family)
    rng = np.random.default_rng(0)
    T, out = fam.max_episode_steps, {}
    for t in fam.all_tasks:
        out[int(t)] = [Episode(rng.normal(0, 1, (T, fam.obs_dim)).astype(np.float32),
                               rng.uniform(-1, 1, (T, fam.act_dim)).astype(np.float32),
                               rng.normal(0, 1, T).astype(np.float32), int(t),
                               last_observation=rng.normal(0, 1, fam.obs_dim).astype(np.float32))
                       for _ in range(n_eps)]
    return out


def variants(cfg: Any) -> dict[str, Any]:
    out = {"before": (cfg, False), "lean": (cfg, True)}
    if cpu_has_fast_bf16():
        out["lean+bf16"] = (replace(cfg, **{"train.amp": "bf16"}), True)
    return out


def measure(preset: str, threads: int, reps: int, updates: int, n_eps: int) -> dict[str, Any]:
    cfg = make_config(ROOT / "configs" / "cpu" / f"{preset}_csro.yaml", ["train.amp=none"])
    eps = synthetic(cfg.family, n_eps)
    loop.load_episodes = lambda d, f, q, ts, r=1.0: {int(t): eps[int(t)] for t in ts}
    loop.load_prompts = lambda d, f, ts: {int(t): eps[int(t)][:2] for t in ts}
    loop.check_task_params = lambda *a, **k: None
    torch.set_num_threads(threads)
    learner = get_learner(cfg)
    sampler, info = loop.make_sampler(cfg)
    dev = torch.device("cpu")
    runs = {}
    for name, (c, lean) in variants(cfg).items():
        model = learner.build_model(c, info)  # one model each: a variant's steps do not move another's
        runs[name] = learner.make_update(c, model, learner.make_optimizer(model, c), dev, lean=lean)
        runs[name](sampler.sample_torch(dev))  # warm-up
    secs: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(reps):
        for name, update in runs.items():
            batches = [sampler.sample_torch(dev) for _ in range(updates)]
            tic = time.perf_counter()
            for b in batches:
                update(b)
            secs[name].append((time.perf_counter() - tic) / updates)
    med = {k: statistics.median(v) for k, v in secs.items()}
    c = cfg.model.csro
    return {"preset": preset, "threads": threads, "brac": c.brac, "dual_steps": c.dual_steps,
            "meta_batch": c.meta_batch, "batch_size": c.batch_size, "context_batch": c.context_batch,
            "s_per_update": med, "all_s": secs,
            "speedup_vs_before": {k: med["before"] / v for k, v in med.items()}}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--presets", default="point_robot,cheetah_vel")
    ap.add_argument("--threads", default="1,2")
    ap.add_argument("--reps", type=int, default=5)
    ap.add_argument("--updates", type=int, default=3)
    ap.add_argument("--json", default="")
    ap.add_argument("--smoke", action="store_true", help="1 rep of 1 update, 2 episodes a task (a quick check)")
    args = ap.parse_args()
    reps, updates, n_eps = (1, 1, 2) if args.smoke else (args.reps, args.updates, 45)
    load0 = os.getloadavg()
    rows = [measure(p, int(t), reps, updates, n_eps) for p in args.presets.split(",")
            for t in args.threads.split(",")]
    for r in rows:
        line = ", ".join(f"{k} {v:.3f} s ({r['speedup_vs_before'][k]:.2f}x)" for k, v in r["s_per_update"].items())
        print(f"{r['preset']:12s} threads {r['threads']}: {line}")
    out = {"cpu": cpu_info(), "loadavg_before": load0, "loadavg_after": os.getloadavg(), "rows": rows,
           "command": " ".join(sys.argv)}
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        atomic_write_json(args.json, out)


if __name__ == "__main__":
    main()
