"""How well a collection's SAC checkpoints do their task: sampled actions (as the datasets are written) vs the mean.

    .venv/bin/python benchmarks/expert_tracking.py --data-dir data/cpu-study --family cheetah_vel --json out.json

For each task (default: the family's test tasks) the checkpoint that the collection picked as
its expert (``lpdt data info``'s "SAC checkpoints chosen") is rolled out twice with the same env
seeds: with actions sampled from the squashed Gaussian (how the expert datasets are collected,
as in Meta-DT's ``get_datasets.py``) and with its mean action (deterministic; how checkpoints are
scored). Printed per task: mean return, and on Cheetah-vel the mean |v − v*| of the episodes
(``multitask_vs_pertask.summarise``, shared with that benchmark). The gap between the two rows is the exploration
noise of SAC's fixed temperature (``collect.ent_coef``) that the behaviour data carry.
``--noise-scales 0.5 0.25`` adds a row per lower temperature (``collect.rollout_noise``: the
policy's std scaled by that factor, the same draws), to choose a collection's rollout noise.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


def mode_name(scale: float) -> str:
    """The result key of one noise scale: ``sampled`` (1), ``mean`` (0), else ``noise_<scale>``."""
    return {1.0: "sampled", 0.0: "mean"}.get(float(scale), f"noise_{float(scale):g}")


def measure(data_dir: str, family: str, tasks: list[int] | None, episodes: int,
            noise_scales: tuple[float, ...] = ()) -> dict[str, Any]:
    """``{"tasks": [...], "sampled": {...}, "mean": {...}, "noise_0.5": {...}, "modes": [...]}``,
    each mode ``{"returns": [...], "vel_err": [...] | None}``."""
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
    scales = [1.0, *[float(z) for z in noise_scales if float(z) not in (0.0, 1.0)], 0.0]
    out["modes"] = [mode_name(z) for z in scales]
    for z in scales:  # the same env seeds and noise draws in every mode
        eps = rollout(pol, fam, tasks, episodes, z == 0.0, [7000 + t for t in tasks], noise_scale=z)
        out[mode_name(z)] = summarise(fam, tasks, eps)
    return out


def table(res: dict[str, Any]) -> str:
    """A markdown table of :func:`measure`'s result, one row per task and a mean row, a column pair per mode."""
    modes = res.get("modes", ["sampled", "mean"])
    label = {"sampled": "sampled", "mean": "mean action"}
    names = [label.get(m, m.replace("noise_", "noise × ")) for m in modes]
    vel = res[modes[0]]["vel_err"] is not None
    head = "| task | expert checkpoint |" + "".join(f" return, {n} |" for n in names)
    if vel:
        head += "".join(f" \\|v − v*\\|, {n} |" for n in names)
    lines = [head, "|" + "---|" * (2 + len(modes) * (2 if vel else 1))]
    for i, (t, s) in enumerate(zip(res["tasks"], res["expert_step"], strict=True)):
        line = f"| {t} | {s} |" + "".join(f" {res[m]['returns'][i]:.1f} |" for m in modes)
        if vel:
            line += "".join(f" {res[m]['vel_err'][i]:.3f} |" for m in modes)
        lines.append(line)
    line = "| mean | |" + "".join(f" {np.mean(res[m]['returns']):.1f} |" for m in modes)
    if vel:
        line += "".join(f" {np.mean(res[m]['vel_err']):.3f} |" for m in modes)
    lines.append(line)
    return "\n".join(lines)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data-dir", default="data/cpu-study")
    p.add_argument("--family", default="cheetah_vel")
    p.add_argument("--tasks", type=int, nargs="+", default=None, help="default: the family's test tasks")
    p.add_argument("--episodes", type=int, default=10, help="episodes per task and mode")
    p.add_argument("--noise-scales", type=float, nargs="*", default=[],
                   help="extra rollout noise scales between 0 (mean) and 1 (sampled), e.g. 0.5 0.25")
    p.add_argument("--json", type=Path)
    a = p.parse_args()
    res = measure(a.data_dir, a.family, a.tasks, a.episodes, tuple(a.noise_scales))
    print(table(res))
    if a.json:
        a.json.write_text(json.dumps(res, indent=2) + "\n")


if __name__ == "__main__":
    main()
