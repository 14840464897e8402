"""Per-task SAC (the reference path) vs one task-conditioned SAC, on a few tasks of a family.

    .venv/bin/python benchmarks/multitask_vs_pertask.py --steps 30000 --json out.json

Both train for ``--steps`` env steps per task with the same SAC settings (``collect.*``
defaults, overridable below): the per-task ensemble (``collect.backend=ensemble``) only on the
``--eval-tasks`` (each task learns alone, so the others would not change its result), the
task-conditioned SAC (``collect.backend=multitask``) on all of the family's tasks, as a
collection runs it. Every checkpoint is scored on the eval tasks with deterministic episodes;
printed per checkpoint: mean return per task, and on Cheetah-vel the mean |v − v*| (from the
episodes' observations, :func:`lpdt.envs.cheetah.velocity_error`). Wall time of each path too.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import time
from pathlib import Path
from typing import Any

import numpy as np


class TenPercent:
    """A progress callback printing a line every 10 % of the steps (a stopped run still shows its pace)."""

    def __init__(self, name: str, total: int) -> None:
        self.name, self.total, self.done, self.tic = name, total, 0, time.perf_counter()

    def __call__(self, n: int) -> None:
        before, self.done = self.done, self.done + n
        if self.done * 10 // self.total > before * 10 // self.total:
            took = time.perf_counter() - self.tic
            print(f"  {self.name}: {self.done} / {self.total} steps, {took:.0f} s", flush=True)


def summarise(fam: Any, tasks: list[int], eps: list[list[Any]]) -> dict[str, Any]:
    """``{"returns": [...], "vel_err": [...] | None, "goal_velocity": [...] | None}``: per task (row of ``eps``),
    the mean return, on Cheetah-vel the mean |v − v*| (:func:`lpdt.envs.cheetah.velocity_error`) and on Ant-dir
    the mean velocity along the goal direction (:func:`lpdt.envs.ant_reward.goal_velocity`) of its episodes."""
    from lpdt.envs.cheetah import velocity_error

    rets = [float(np.mean([e.ret for e in row])) for row in eps]
    err = goal = None
    if fam.name == "cheetah_vel":
        err = [float(np.mean([velocity_error(e.observations, e.last_observation, fam.task_params(t)["velocity"])
                              for e in row])) for t, row in zip(tasks, eps, strict=True)]
    if fam.name == "ant_dir":
        from lpdt.envs.ant_reward import goal_velocity

        goal = [float(np.mean([goal_velocity(e.rewards, e.actions).mean() for e in row])) for row in eps]
    return {"returns": rets, "vel_err": err, "goal_velocity": goal}


def score(fam: Any, res: Any, rows: list[int], tasks: list[int], episodes: int) -> dict[int, dict[str, Any]]:
    """``{step: {"returns": [...], "vel_err": [...] | None}}`` of the result's checkpoints on ``tasks``."""
    from lpdt.collect.policy import Policy, rollout

    out: dict[int, dict[str, Any]] = {}
    envs: dict[int, list[Any]] = {}
    for s in res.steps:
        w = {k: v[rows] for k, v in res.actor[s].items()}
        eps = rollout(Policy(w, res.low, res.high), fam, tasks, episodes, True, [1000 + t for t in tasks], envs)
        out[s] = summarise(fam, tasks, eps)
    for group in envs.values():
        for env in group:
            env.close()
    return out


def main(argv: list[str] | None = None) -> None:
    """Train both paths, score, print, optionally write JSON."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--family", default="cheetah_vel")
    p.add_argument("--eval-tasks", type=int, nargs="+", default=[45, 46, 47, 48, 49])
    p.add_argument("--steps", type=int, default=30000, help="SAC env steps per task")
    p.add_argument("--checkpoints", type=int, default=5, help="checkpoints per run (evenly spaced)")
    p.add_argument("--episodes", type=int, default=2, help="deterministic scoring episodes per task")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--paths", nargs="+", default=["multitask", "ensemble"], choices=["multitask", "ensemble"])
    p.add_argument("overrides", nargs="*", metavar="KEY=VALUE", help="collect.* settings, e.g. collect.hidden=256")
    p.add_argument("--json", type=Path)
    args = p.parse_args(argv)

    import torch

    from lpdt.collect.jobs import matmul_precision, worker_setup
    from lpdt.collect.sac_ensemble import train_ensemble
    from lpdt.config import make_config
    from lpdt.envs import get_family

    worker_setup()
    torch.set_num_threads(args.threads)
    cfg = make_config(overrides=[f"family={args.family}", *args.overrides])
    c = dataclasses.replace(cfg.collect, checkpoint_every=max(1, args.steps // args.checkpoints))
    fam = get_family(args.family)
    tasks = list(args.eval_tasks)
    results: dict[str, Any] = {"family": args.family, "steps": args.steps, "eval_tasks": tasks,
                               "collect": dataclasses.asdict(c), "paths": {}}
    for path in args.paths:
        train_on = list(fam.all_tasks) if path == "multitask" else tasks
        tic = time.perf_counter()
        progress = TenPercent(path, args.steps)
        with matmul_precision(c.matmul_precision):
            res = train_ensemble(fam, train_on, args.steps, c, seed=0, keep_episodes=0, progress=progress,
                                 multitask=path == "multitask")
        wall = time.perf_counter() - tic
        rows = [train_on.index(t) for t in tasks]
        sc = score(fam, res, rows, tasks, args.episodes)
        results["paths"][path] = {"train_tasks": len(train_on), "wall_s": wall, "checkpoints": sc}
        print(f"{path}: {len(train_on)} tasks x {args.steps} steps in {wall:.0f} s", flush=True)
        for s, r in sc.items():
            err = "" if r["vel_err"] is None else f"  mean |v-v*| {np.mean(r['vel_err']):.3f}"
            if r["goal_velocity"] is not None:
                err += f"  goal velocity {np.mean(r['goal_velocity']):.2f} m/s"
            print(f"  step {s}: return {np.mean(r['returns']):8.1f}  per task "
                  + " ".join(f"{x:.1f}" for x in r["returns"]) + err, flush=True)
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))


if __name__ == "__main__":
    main()
