"""SAC collection throughput on one family, side by side in one run, and where a step's time goes.

    .venv/bin/python benchmarks/sac_throughput.py                          # Cheetah-vel, the defaults below
    .venv/bin/python benchmarks/sac_throughput.py --tasks 5 25 50 --threads 1 2 --precision highest medium
    .venv/bin/python benchmarks/sac_throughput.py --family ant_dir --backends multitask --tasks 50 --threads 1 2 \
        --precision highest --hidden 256 --batch-size 256 --overlap off on    # collect.overlap_updates side by side

Measured, all on the same family in one process (so machine load affects every row alike):

1. Stable-Baselines3 SAC on one task (``collect.backend=sb3``, the reference path), env steps/s;
2. the task-batched ensemble (``collect.backend=ensemble``) with T tasks, env steps/s summed over tasks;
3. the task-conditioned SAC (``collect.backend=multitask``) over T tasks, env steps/s summed over tasks;

each timed after ``--learning-starts`` random steps, at every ``--threads`` × ``--precision`` × ``--overlap``
(``collect.overlap_updates``: the gradient step in a second thread while the envs step)
(``collect.matmul_precision``: ``medium`` lets matmuls use bfloat16 where the CPU has it, e.g.
AMX). Then a profile of one ensemble step with T tasks, split into its parts (each timed alone
on the same agent): acting (actor forward + sampling, numpy <-> torch), stepping the T envs
(the Python loop of ``train_ensemble``, MuJoCo included), storing the transitions, and the
gradient update (critic + actor + target). The table's ratio column is against SB3.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from collection_cost import StepClock  # noqa: E402


def timed(fn: Any, steps: int, warm: int = 5) -> float:
    """Seconds per call of ``fn`` (after ``warm`` untimed calls)."""
    for _ in range(warm):
        fn()
    tic = time.perf_counter()
    for _ in range(steps):
        fn()
    return (time.perf_counter() - tic) / steps


def rate(fam: Any, cfg: Any, backend: str, tasks: list[int], steps: int, seed: int) -> float:
    """Env steps/s summed over ``tasks`` of one SAC backend, after learning_starts."""
    clock = StepClock(cfg.learning_starts)
    total = cfg.learning_starts + steps
    if backend == "sb3":
        from lpdt.collect.sac_sb3 import train_sb3

        train_sb3(fam, tasks[0], total, cfg, seed, keep_episodes=0, progress=clock)
        return clock.rate()
    from lpdt.collect.sac_ensemble import train_ensemble

    train_ensemble(fam, tasks, total, cfg, seed, "cpu", keep_episodes=0, progress=clock,
                   multitask=backend == "multitask")
    return clock.rate() * len(tasks)


def profile(fam: Any, cfg: Any, tasks: list[int], steps: int, seed: int) -> dict[str, float]:
    """Milliseconds per ensemble step in each part (act, env, store, update) for ``tasks``."""
    from lpdt.collect.sac_ensemble import EnsembleSAC

    n = len(tasks)
    agent = EnsembleSAC(n, fam.obs_dim, fam.act_dim, cfg.hidden, cfg.lr, cfg.gamma, cfg.tau, cfg.ent_coef,
                        cfg.batch_size, 10_000, seed)
    envs = [fam.make_env(t) for t in tasks]
    obs = np.stack([e.reset(seed=i)[0] for i, e in enumerate(envs)]).astype(np.float32)
    low, high = fam.action_bounds()
    cur: list[list[list]] = [[[], [], []] for _ in range(n)]
    a = np.zeros((n, fam.act_dim), np.float32)

    def act() -> None:
        nonlocal a
        a = agent.act(torch.as_tensor(obs)).numpy()

    def env_step() -> None:  # the loop body of train_ensemble, bookkeeping included
        nonlocal obs
        env_a = ((high + low) / 2 + (high - low) / 2 * a).astype(np.float32)
        new = obs.copy()
        for i, env in enumerate(envs):
            o2, r, te, tr, _ = env.step(env_a[i])
            c = cur[i]
            c[0].append(obs[i].copy())
            c[1].append(env_a[i])
            c[2].append(float(r))
            new[i] = o2
            if te or tr:
                cur[i] = [[], [], []]
                new[i] = env.reset()[0]
        obs = new

    zeros = np.zeros(n, np.float32)

    def store() -> None:
        agent.add(*(torch.as_tensor(x) for x in (obs, a, zeros, obs, zeros)))

    for _ in range(cfg.batch_size):
        store()
    out = {"act": timed(act, steps), "env": timed(env_step, steps), "store": timed(store, steps),
           "update": timed(agent.update, steps)}
    for env in envs:
        env.close()
    return {k: 1e3 * v for k, v in out.items()}


def main(argv: list[str] | None = None) -> None:
    """Measure, print a markdown table and the profile, optionally write JSON."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--family", default="cheetah_vel")
    p.add_argument("--tasks", type=int, nargs="+", default=[10, 50], help="task counts T for ensemble/multitask")
    p.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    p.add_argument("--precision", nargs="+", default=["highest", "medium"])
    p.add_argument("--steps", type=int, default=300, help="timed SAC steps (per task) after learning_starts")
    p.add_argument("--sb3-steps", type=int, default=600)
    p.add_argument("--learning-starts", type=int, default=300)
    p.add_argument("--hidden", type=int, default=128, help="collect.hidden (SB3 uses the same width)")
    p.add_argument("--batch-size", type=int, default=256, help="collect.batch_size")
    p.add_argument("--backends", nargs="+", default=["ensemble", "multitask"], choices=["ensemble", "multitask"])
    p.add_argument("--overlap", nargs="+", default=["off"], choices=["off", "on"],
                   help="collect.overlap_updates settings to time (each row once per setting)")
    p.add_argument("--profile-tasks", type=int, default=50)
    p.add_argument("--json", type=Path, help="write the figures here")
    args = p.parse_args(argv)

    from lpdt.collect.jobs import matmul_precision, worker_setup
    from lpdt.config import CollectConfig
    from lpdt.envs import get_family

    worker_setup()
    fam = get_family(args.family)
    cfg = dataclasses.replace(CollectConfig(), learning_starts=args.learning_starts, hidden=args.hidden,
                              batch_size=args.batch_size)
    rows: list[dict[str, Any]] = []
    torch.set_num_threads(1)
    sb3 = rate(fam, cfg, "sb3", fam.all_tasks[:1], args.sb3_steps, 0)
    rows.append({"backend": "sb3", "tasks": 1, "threads": 1, "precision": "highest", "overlap": "off",
                 "steps_s": sb3})
    print(f"sb3: {sb3:.0f} env-steps/s", flush=True)
    for threads in args.threads:
        torch.set_num_threads(threads)
        for prec in args.precision:
            with matmul_precision(prec):
                for backend in args.backends:
                    for t in args.tasks:
                        for ov in args.overlap:
                            c = dataclasses.replace(cfg, overlap_updates=ov == "on")
                            r = rate(fam, c, backend, fam.all_tasks[:t], args.steps, 0)
                            rows.append({"backend": backend, "tasks": t, "threads": threads, "precision": prec,
                                         "overlap": ov, "steps_s": r})
                            print(f"{backend} T={t} threads={threads} {prec} overlap {ov}: {r:.0f} env-steps/s "
                                  f"({r / sb3:.1f}x SB3)", flush=True)
    torch.set_num_threads(max(args.threads))
    with matmul_precision(args.precision[-1]):
        prof = profile(fam, cfg, fam.all_tasks[: args.profile_tasks], 50, 0)
    print()
    print("| backend | tasks | torch threads | matmul precision | overlap | env-steps/s (all tasks) | × SB3 |")
    print("|---|---:|---:|---|---|---:|---:|")
    for r in rows:
        print(f"| {r['backend']} | {r['tasks']} | {r['threads']} | {r['precision']} | {r['overlap']} "
              f"| {r['steps_s']:,.0f} | {r['steps_s'] / sb3:.1f} |")
    total = sum(prof.values())
    print(f"\nensemble step, T={args.profile_tasks}, threads={max(args.threads)}, {args.precision[-1]}: "
          f"{total:.1f} ms = " + ", ".join(f"{k} {v:.1f} ms ({100 * v / total:.0f}%)" for k, v in prof.items()))
    if args.json:
        args.json.write_text(json.dumps({"family": args.family, "hidden": args.hidden, "rows": rows,
                                         "profile_ms": prof, "profile_tasks": args.profile_tasks}, indent=1))


if __name__ == "__main__":
    main()
