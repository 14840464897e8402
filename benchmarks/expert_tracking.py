"""How well a collection's SAC checkpoints do their task: sampled actions (as the datasets are written) vs the mean.

    .venv/bin/python benchmarks/expert_tracking.py --data-dir data/cpu-study --family cheetah_vel --json out.json

For each task (default: the family's test tasks) the checkpoint that the collection picked as
its expert (``lpdt data info``'s "SAC checkpoints chosen") is rolled out twice with the same env
seeds: with actions sampled from the squashed Gaussian (how the expert datasets are collected,
as in Meta-DT's ``get_datasets.py``) and with its mean action (deterministic; how checkpoints are
scored). Printed per task: mean return, and on Cheetah-vel the mean |v − v*| of the episodes
(``multitask_vs_pertask.summarise``, shared with that benchmark). The gap between the two rows is the exploration
noise of SAC's fixed temperature (``collect.ent_coef``) that the behaviour data carry.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def measure(data_dir: str, family: str, tasks: list[int] | None, episodes: int) -> dict[str, Any]:
    """``{"tasks": [...], "sampled": {...}, "mean": {...}}``, each ``{"returns": [...], "vel_err": [...] | None}``."""
    from multitask_vs_pertask import summarise  # benchmarks/ is sys.path[0] when run as a script

    from lpdt.collect.jobs import checkpoint_path
    from lpdt.collect.policy import Policy, load_task_checkpoints, rollout
    from lpdt.data.storage import read_manifest
    from lpdt.envs import get_family

    fam = get_family(family)
    man = read_manifest(data_dir, family)
    tasks = list(tasks if tasks is not None else man["splits"]["test"])
    steps = {int(d["task_id"]): int(d["expert_step"]) for d in man["datasets"].values() if d.get("quality") == "expert"}
    missing = [t for t in tasks if t not in steps]
    if missing:
        raise SystemExit(f"tasks {missing} have no chosen expert checkpoint in {data_dir}: collect them first")
    cks = {t: load_task_checkpoints(checkpoint_path(data_dir, family, t)) for t in tasks}
    pol = Policy.stack([cks[t].policy(steps[t]) for t in tasks])
    out: dict[str, Any] = {"family": family, "data_dir": data_dir, "tasks": tasks,
                           "expert_step": [steps[t] for t in tasks], "episodes": episodes}
    for name, det in (("sampled", False), ("mean", True)):
        eps = rollout(pol, fam, tasks, episodes, det, [7000 + t for t in tasks])
        out[name] = summarise(fam, tasks, eps)
    return out


def table(res: dict[str, Any]) -> str:
    """A markdown table of :func:`measure`'s result, one row per task and a mean row."""
    vel = res["sampled"]["vel_err"] is not None
    head = "| task | expert checkpoint | return, sampled | return, mean action |"
    head += " \\|v − v*\\|, sampled | \\|v − v*\\|, mean action |" if vel else ""
    lines = [head, "|" + "---|" * (6 if vel else 4)]
    rows = list(zip(res["tasks"], res["expert_step"], res["sampled"]["returns"], res["mean"]["returns"], strict=True))
    for i, (t, s, a, b) in enumerate(rows):
        line = f"| {t} | {s} | {a:.1f} | {b:.1f} |"
        if vel:
            line += f" {res['sampled']['vel_err'][i]:.3f} | {res['mean']['vel_err'][i]:.3f} |"
        lines.append(line)
    line = f"| mean | | {np.mean(res['sampled']['returns']):.1f} | {np.mean(res['mean']['returns']):.1f} |"
    if vel:
        line += f" {np.mean(res['sampled']['vel_err']):.3f} | {np.mean(res['mean']['vel_err']):.3f} |"
    lines.append(line)
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data-dir", default="data/cpu-study")
    p.add_argument("--family", default="cheetah_vel")
    p.add_argument("--tasks", type=int, nargs="+", default=None, help="default: the family's test tasks")
    p.add_argument("--episodes", type=int, default=10, help="episodes per task and mode")
    p.add_argument("--json", type=Path)
    a = p.parse_args()
    res = measure(a.data_dir, a.family, a.tasks, a.episodes)
    print(table(res))
    if a.json:
        a.json.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
