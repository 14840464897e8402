"""What paper-scale data collection costs on this machine, per task family (not a test).

    .venv/bin/python benchmarks/collection_cost.py                       # the four MuJoCo / Meta-World families
    .venv/bin/python benchmarks/collection_cost.py --families cheetah_vel --sb3-steps 500

For each family it measures, on one CPU thread (as a collection worker runs):

1. SAC env steps/s of the SB3 reference path (``collect.backend=sb3``): one task, ``--sb3-steps``
   steps timed after ``learning_starts`` random steps (one gradient step per env step);
2. SAC env steps/s of the ensemble path (``collect.backend=ensemble``): ``--ens-tasks`` tasks in
   one batched network, ``--ens-steps`` steps per task after ``learning_starts``, counted over all
   its tasks;
3. env steps/s of the rollout stage (the trained ensemble's actor, stochastic, all its tasks ×
   ``--rollout-episodes`` episodes stepped together), which scores checkpoints and writes datasets.

Then it scales them to the paper preset ``configs/paper/<family>.yaml`` (every task of the family,
the family's SAC steps, default checkpointing and dataset sizes) and prints a markdown table of
CPU-hours: SAC training (tasks × SAC steps / rate) for both paths, and the rollout stage
(checkpoint scoring: SAC steps / checkpoint_every checkpoints × checkpoint_eval_episodes episodes;
datasets: qualities × episodes + prompt episodes; all × episode length, per task). Wall-clock time
is about CPU-hours / workers. Model updates dominate SAC; rates on a loaded machine are lower bounds.
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

DEFAULT_FAMILIES = ["cheetah_vel", "cheetah_dir", "ant_dir", "reach"]
PAPER_CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "paper"


class StepClock:
    """A progress callback that notes when ``start`` steps are done and when the last step is."""

    def __init__(self, start: int) -> None:
        self.start = start
        self.done, self.t_start, self.t_end = 0, None, None

    def __call__(self, n: int) -> None:
        """Count ``n`` more steps (per task)."""
        self.done += int(n)
        now = time.perf_counter()
        if self.t_start is None and self.done >= self.start:
            self.t_start, self.start = now, self.done  # exact count at the mark (calls come every 10 steps)
        self.t_end = now

    def rate(self) -> float:
        """Steps per second after the mark."""
        if self.t_start is None or self.t_end is None or self.t_end <= self.t_start:
            raise RuntimeError("not enough steps after learning_starts to time")
        return (self.done - self.start) / (self.t_end - self.t_start)


def measure_sb3(fam: Any, cfg: Any, steps: int, seed: int) -> float:
    """SAC env steps/s of SB3 on one task after learning_starts."""
    from lpdt.collect.sac_sb3 import train_sb3

    clock = StepClock(cfg.learning_starts)
    train_sb3(fam, fam.train_tasks[0], cfg.learning_starts + steps, cfg, seed, keep_episodes=0, progress=clock)
    return clock.rate()


def measure_ensemble(fam: Any, cfg: Any, tasks: list[int], steps: int, seed: int) -> tuple[float, Any]:
    """SAC env steps/s (summed over ``tasks``) of the ensemble after learning_starts; and its result."""
    from lpdt.collect.sac_ensemble import train_ensemble

    clock = StepClock(cfg.learning_starts)
    res = train_ensemble(fam, tasks, cfg.learning_starts + steps, cfg, seed, "cpu", keep_episodes=0, progress=clock)
    return clock.rate() * len(tasks), res


def measure_rollout(fam: Any, res: Any, episodes: int, seed: int) -> float:
    """Env steps/s of stochastic rollouts of the ensemble's last actor (all tasks × episodes together)."""
    from lpdt.collect.policy import Policy, rollout

    pol = Policy(res.actor[res.steps[-1]], res.low, res.high)
    envs: dict[int, list[Any]] = {}
    rollout(pol, fam, res.task_ids, 1, False, [seed] * len(res.task_ids), envs)  # builds the envs; warm-up
    tic = time.perf_counter()
    out = rollout(pol, fam, res.task_ids, episodes, False, [seed + 1] * len(res.task_ids), envs)
    elapsed = time.perf_counter() - tic
    for group in envs.values():
        for env in group:
            env.close()
    return sum(len(e) for eps in out for e in eps) / elapsed


def paper_workload(name: str) -> dict[str, Any]:
    """Tasks, SAC steps and rollout env steps per task of the paper preset of ``name``."""
    from lpdt.config import make_config
    from lpdt.envs import get_family

    cfg = make_config(PAPER_CONFIGS / f"{name}.yaml")
    fam, c = get_family(name), cfg.collect
    sac = int(c.sac_steps or fam.sac_steps)
    n_ckpt = -(-sac // c.checkpoint_every)  # every checkpoint_every steps, plus the last
    episodes = n_ckpt * c.checkpoint_eval_episodes + len(c.qualities) * c.episodes + c.prompt_episodes
    tasks = len(c.tasks) if c.tasks else len(fam.all_tasks)
    return {"tasks": tasks, "sac_steps": sac, "rollout_steps": episodes * fam.max_episode_steps,
            "checkpoints": n_ckpt}


def measure_family(name: str, args: argparse.Namespace, log: Callable[[str], None]) -> dict[str, Any]:
    """Every measurement and estimate of one family."""
    from lpdt.config import CollectConfig
    from lpdt.envs import get_family

    fam = get_family(name)
    cfg = dataclasses.replace(CollectConfig(), learning_starts=args.learning_starts)
    tic = time.perf_counter()
    sb3 = measure_sb3(fam, cfg, args.sb3_steps, args.seed)
    log(f"{name}: SB3 {sb3:.0f} steps/s ({time.perf_counter() - tic:.0f} s)")
    tasks = fam.all_tasks[: args.ens_tasks]
    tic = time.perf_counter()
    ens, res = measure_ensemble(fam, cfg, tasks, args.ens_steps, args.seed)
    log(f"{name}: ensemble of {len(tasks)} {ens:.0f} steps/s ({time.perf_counter() - tic:.0f} s)")
    roll = measure_rollout(fam, res, args.rollout_episodes, args.seed)
    log(f"{name}: rollout {roll:.0f} steps/s")
    w = paper_workload(name)
    sac_total = w["tasks"] * w["sac_steps"]
    return {"family": name, **w, "sb3": sb3, "ens": ens, "ens_tasks": len(tasks), "roll": roll,
            "sb3_h": sac_total / sb3 / 3600, "ens_h": sac_total / ens / 3600,
            "roll_h": w["tasks"] * w["rollout_steps"] / roll / 3600}


def markdown(rows: list[dict[str, Any]]) -> str:
    """The results as a markdown table."""
    lines = [
        "| family | tasks × SAC steps | SB3 steps/s | ensemble steps/s (tasks) | SAC CPU-h, SB3 | SAC CPU-h, ensemble "
        "| rollout steps/s | rollout env steps / task (checkpoints) | rollout CPU-h |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['family']} | {r['tasks']} × {r['sac_steps']:,} | {r['sb3']:,.0f} "
            f"| {r['ens']:,.0f} ({r['ens_tasks']}) | {r['sb3_h']:,.1f} | {r['ens_h']:,.1f} | {r['roll']:,.0f} "
            f"| {r['rollout_steps']:,} ({r['checkpoints']:,}) | {r['roll_h']:,.1f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Parse the arguments, measure every family, print the table."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--families", nargs="+", default=DEFAULT_FAMILIES)
    p.add_argument("--sb3-steps", type=int, default=1000, help="timed SB3 steps after learning_starts")
    p.add_argument("--ens-tasks", type=int, default=5, help="tasks in the ensemble")
    p.add_argument("--ens-steps", type=int, default=500, help="timed ensemble steps per task after learning_starts")
    p.add_argument("--learning-starts", type=int, default=100, help="untimed random-action steps first")
    p.add_argument("--rollout-episodes", type=int, default=2, help="episodes per task in the rollout timing")
    p.add_argument("--threads", type=int, default=1, help="torch threads (collection workers use 1)")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args(argv)

    import torch

    from lpdt.collect.jobs import worker_setup

    worker_setup()  # what a collection worker does: one torch thread, malloc tuning
    torch.set_num_threads(args.threads)
    rows = [measure_family(name, args, lambda s: print(s, flush=True)) for name in args.families]
    print()
    print(markdown(rows))


if __name__ == "__main__":
    main()
