"""Where does an Ant-dir run's return go? Progress along the goal, control cost and action size, beside the data.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/ant_control.py \\
        runs/ant-dir-cpu-table1/corro_ant_dir_expert-r1.0_205933_s0 --checkpoints 500 last "eval.seeds=[0]" \\
        --json results/ant-dir-cpu-table1/control.json

Ant-dir's reward (:mod:`lpdt.envs.ant_reward`) is ``v · goal − 0.5 ||a||² + 1`` per step and never terminates, so
an episode's return splits exactly into its progress along the goal direction (``Σ v · goal``, the forward
part), its control cost (``0.5 Σ ||a||²``) and the 200-step survival bonus. A return below the random policy's
(~−67) can be either moving away from the goal or paying more control cost than any progress earns; this says
which. Each checkpoint is evaluated exactly as ``lpdt eval`` does it (the run's own eval settings unless
overridden, through ``dt_tracking.recorded_eval``), with its policy wrapped to record its actions and rewards.
The same split of the expert data is printed beside it: the training tasks' episodes the run trained on (its
``train.quality`` and ``train.ratio``) and the test tasks' prompt sets. Columns, per run and checkpoint (mean
over test tasks, eval seeds and episodes): return, forward part, control cost, mean ||a||² per step, and the
share of action entries at |a| > 0.95 (the box is ±1).
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import Any

import numpy as np
from dt_tracking import eval_file_check, print_checks, recorded_eval

SATURATED = 0.95
"""An action entry with |a| above this counts as saturated (the Ant's box is ±1)."""


def split(actions: np.ndarray, rewards: np.ndarray) -> dict[str, float]:
    """Return, forward part, control cost, mean ||a||² and saturated share of episodes ``actions [T, N, 8]``,
    ``rewards [T, N]``, each a mean over the N episodes (sums over T)."""
    from lpdt.envs.ant_reward import CTRL_COST, goal_velocity

    a = np.asarray(actions, np.float64)
    r = np.asarray(rewards, np.float64)
    forward = np.array([goal_velocity(r[:, i], a[:, i]).sum() for i in range(a.shape[1])])  # [N]
    sq = np.sum(np.square(a), axis=2)  # [T, N]
    return {"return": float(r.sum(0).mean()), "forward": float(forward.mean()),
            "ctrl_cost": float(CTRL_COST * sq.sum(0).mean()), "sq_action": float(sq.mean()),
            "saturated": float(np.mean(np.abs(a) > SATURATED))}


def measure(run: str, checkpoint: str, overrides: list[str], data_dir: str | None) -> dict[str, Any]:
    """The split of one checkpoint's evaluation (over all eval seeds), and the eval-file check."""
    res, recs, fam, ecfg = recorded_eval(run, checkpoint, overrides, data_dir)
    if fam.name != "ant_dir":
        raise SystemExit(f"{run}: family {fam.name!r}; this benchmark measures ant_dir runs only")
    actions = np.concatenate([np.stack(r.actions) for r in recs], axis=1)  # [T, seeds x envs, 8]
    rewards = np.concatenate([np.stack(r.rewards) for r in recs], axis=1)  # [T, seeds x envs]
    out = {"run": Path(run).name, "checkpoint": checkpoint, "episodes": ecfg.episodes, "seeds": list(ecfg.seeds),
           "target": res["target"], **split(actions, rewards), "score": res["mean"],
           "eval_file": eval_file_check(run, ecfg, res)}
    if not np.isclose(out["return"], res["mean"]):  # every env runs the full 200 steps: the same mean
        raise SystemExit(f"{run}: recorded return {out['return']:.3f} differs from the evaluation's {res['mean']:.3f}")
    return out


def data_split(run: str, data_dir: str | None) -> list[dict[str, Any]]:
    """The same split of the expert data a run saw: its training tasks' episodes and the test prompt sets."""
    from lpdt.data.storage import load_episodes, load_prompts
    from lpdt.envs import family_from_config
    from lpdt.runs import read_run_config

    cfg = read_run_config(run)
    fam = family_from_config(cfg)
    ddir = data_dir or cfg.data_dir
    rows = []
    for name, eps in (
        (f"data: training tasks ({cfg.train.quality}, ratio {cfg.train.ratio:g})",
         load_episodes(ddir, fam, cfg.train.quality, fam.train_tasks, cfg.train.ratio)),
        ("data: test prompt sets", load_prompts(ddir, fam, fam.test_tasks)),
    ):
        flat = [e for es in eps.values() for e in es]
        if len({len(e) for e in flat}) != 1:
            raise SystemExit(f"{ddir}: episodes of different lengths; the split needs full 200-step episodes")
        acts = np.stack([e.actions for e in flat], axis=1)  # [T, episodes, 8]
        rews = np.stack([e.rewards for e in flat], axis=1)  # [T, episodes]
        rows.append({"run": name, "checkpoint": "", "episodes": len(flat), **split(acts, rews)})
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    """Markdown, a row per run and checkpoint (and the data rows)."""
    lines = ["| run | checkpoint | return | forward | control cost | mean ‖a‖² | |a| > 0.95 |",
             "|---|---|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['run']} | {r['checkpoint']} | {r['return']:.1f} | {r['forward']:.1f} | "
                     f"{r['ctrl_cost']:.1f} | {r['sq_action']:.2f} | {100 * r['saturated']:.0f} % |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Measure every run and checkpoint given and the data of the first run; print, optionally write JSON."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("items", nargs="+", metavar="RUN | eval.KEY=VALUE",
                    help="run folders (with checkpoints) of ant_dir runs, and eval settings that replace the runs' "
                         "own (e.g. eval.episodes=5)")
    ap.add_argument("--checkpoints", nargs="+", default=["last"],
                    help="checkpoints to evaluate, each a step or 'last' (default: last)")
    ap.add_argument("--data-dir", default=None, help="data folder (default: the run's data_dir)")
    ap.add_argument("--json", default=None, help="also write the rows to this JSON file")
    args = ap.parse_args(argv)
    runs = [a for a in args.items if "=" not in a]
    overrides = [a for a in args.items if "=" in a]
    results = [measure(r, c, overrides, args.data_dir) for r in runs for c in args.checkpoints]
    rows = results + data_split(runs[0], args.data_dir)
    print(table(rows))
    print_checks(results)
    if args.json:
        from lpdt.utils import atomic_write_json

        atomic_write_json(args.json, {"rows": rows})


if __name__ == "__main__":
    main()
