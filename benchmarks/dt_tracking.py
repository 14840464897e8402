"""At what speed do trained runs run on Cheetah-vel's test tasks? Velocity per task beside the return.

    .venv/bin/python benchmarks/dt_tracking.py runs/cheetah-cpu/prompt-dt_cheetah_vel_expert-r1.0_*_s0 \\
        runs/cheetah-cpu/meta-dt_cheetah_vel_expert-r1.0_*_s0 --json results/cheetah-cpu/tracking.json

A return says how far a run is from its target speed only summed with the control cost; this
says which way it errs. Each run's checkpoint is evaluated exactly as ``lpdt eval`` does it (the
same prompts, env seeds, target and episodes: the run's own ``eval`` settings unless overridden),
through :func:`lpdt.eval.evaluate.evaluate_model` with its policy wrapped to record the
observations it acts on. From the torso x (``obs[17]``) each step's velocity is
``v_t = (x_{t+1} − x_t) / dt`` (:func:`lpdt.envs.cheetah.velocity_error`) over the first T − 1
steps: the state after the last action never reaches the policy. Printed per run and test task:
v*, mean v, mean |v − v*| and the return, over all eval seeds and episodes. When the run has an
eval file of the same checkpoint and settings, its score must equal the one measured here (a check
that nothing but recording changed; printed as ``matches eval/<label>.json``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
from typing import Any

import numpy as np


class Recorder:
    """A policy that passes everything through and keeps what it saw and did: ``obs``, ``actions`` (one
    ``[N, dim]`` array per step) and ``rewards`` (one ``[N]`` array per step; an ended env's are 0)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.obs: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self.rewards: list[np.ndarray] = []

    def reset(self, n: int) -> None:
        self.obs, self.actions, self.rewards = [], [], []
        self.inner.reset(n)

    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        self.obs.append(np.array(obs, copy=True))
        action = self.inner.act(obs, t)
        self.actions.append(np.array(action, copy=True))
        return action

    def observe(self, rewards: np.ndarray) -> None:
        self.rewards.append(np.array(rewards, copy=True))
        self.inner.observe(rewards)


def speeds(obs: np.ndarray, targets: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Mean velocity and mean |v − v*| per env of one rollout's observations ``[T, N, 20]``; ``targets [N]``."""
    from lpdt.envs.cheetah import velocity_error

    v = np.diff(obs[:, :, 17], axis=0) / dt  # [T-1, N]
    err = np.array([velocity_error(obs[:-1, i], obs[-1, i], float(targets[i]), dt) for i in range(obs.shape[1])])
    return v.mean(0), err


def recorded_eval(run: str, checkpoint: str, overrides: list[str], data_dir: str | None,
                  ) -> tuple[dict[str, Any], list[Recorder], Any, Any]:
    """Evaluate ``run``'s checkpoint as ``lpdt eval RUN eval.KEY=VALUE`` would, each seed's policy recorded:
    ``(result, recorders (one per eval seed), family, eval config)``. Only ``eval.*`` overrides are taken."""
    import yaml

    from lpdt.config import make_config
    from lpdt.envs import family_from_config
    from lpdt.eval.evaluate import evaluate_model
    from lpdt.runs import load_run

    bad = [o for o in overrides if not o.startswith("eval.")]
    if bad:
        raise SystemExit(f"only eval.* overrides are taken, got {', '.join(bad)}")
    model, cfg, info = load_run(run, checkpoint, device="cpu")
    # the run's own eval settings with the overrides on top, as `lpdt eval RUN eval.KEY=VALUE` reads them
    base = yaml.safe_load((Path(run) / "config.yaml").read_text())
    ecfg = make_config(base=base, overrides=[*overrides, f"eval.checkpoint={checkpoint}"]).eval
    recs: list[Recorder] = []

    def wrap(pol: Any) -> Recorder:
        recs.append(Recorder(pol))
        return recs[-1]

    res = evaluate_model(model, cfg, info, ecfg, data_dir, "cpu", run_label=run, wrap_policy=wrap)
    return res, recs, family_from_config(cfg), ecfg


def eval_file_check(run: str, ecfg: Any, res: dict[str, Any]) -> dict[str, Any] | None:
    """``{"path", "score", "matches"}`` against the eval file ``lpdt eval`` wrote for the same checkpoint,
    episodes, target and seeds (None when there is none): recording must change no return."""
    from lpdt.eval.evaluate import result_label
    from lpdt.runs import read_run_config

    # the file `lpdt eval` would have written
    saved = Path(run) / "eval" / f"{result_label(read_run_config(run), ecfg)}.json"
    if not saved.is_file():
        return None
    old = json.loads(saved.read_text())
    if (old["episodes"], old["target"], [s["seed"] for s in old["seeds"]]) != (ecfg.episodes, res["target"],
                                                                                 list(ecfg.seeds)):
        return None
    return {"path": str(saved), "score": old["mean"], "matches": bool(np.isclose(old["mean"], res["mean"]))}


def measure(run: str, checkpoint: str, overrides: list[str], data_dir: str | None) -> dict[str, Any]:
    """``{"run", "tasks", "target_velocity", "velocity", "vel_err", "return", "score", "eval_file"}``, per task."""
    res, recs, fam, ecfg = recorded_eval(run, checkpoint, overrides, data_dir)
    if fam.name != "cheetah_vel":
        raise SystemExit(f"{run}: family {fam.name!r}; this benchmark measures cheetah_vel runs only")
    tasks = res["tasks"]
    targets = np.repeat([fam.task_params(t)["velocity"] for t in tasks], ecfg.episodes)  # env i: task i // episodes
    env = fam.make_env(tasks[0])
    dt = float(env.unwrapped.dt)  # 5 frames x 0.01 s
    env.close()
    per = [speeds(np.stack(r.obs), targets, dt) for r in recs]  # one per eval seed
    v = np.stack([p[0] for p in per]).reshape(len(per), len(tasks), ecfg.episodes).mean((0, 2))
    e = np.stack([p[1] for p in per]).reshape(len(per), len(tasks), ecfg.episodes).mean((0, 2))
    rets = [float(np.mean([s["per_task"][t] for s in res["seeds"]])) for t in tasks]
    return {"run": Path(run).name, "checkpoint": checkpoint, "tasks": tasks, "episodes": ecfg.episodes,
            "seeds": list(ecfg.seeds), "target": res["target"],
            "target_velocity": [float(fam.task_params(t)["velocity"]) for t in tasks],
            "velocity": v.tolist(), "vel_err": e.tolist(), "return": rets, "score": res["mean"],
            "eval_file": eval_file_check(run, ecfg, res)}


def print_checks(results: list[dict[str, Any]]) -> None:
    """One line per result with an ``eval_file``: its score matches the eval file's, or differs."""
    for r in results:
        ef = r["eval_file"]
        if ef is not None:
            state = "matches" if ef["matches"] else f"DIFFERS from ({ef['score']:.3f} vs {r['score']:.3f})"
            print(f"{r['run']}: {state} {ef['path']}")


def table(results: list[dict[str, Any]]) -> str:
    """Markdown: a row per run and test task (v*, mean v, |v − v*|, return), the run's mean last."""
    lines = ["| run | task | v* | mean v | \\|v − v*\\| | return |", "|---|---|---|---|---|---|"]
    for r in results:
        for t, vs, v, e, g in zip(r["tasks"], r["target_velocity"], r["velocity"], r["vel_err"], r["return"],
                                  strict=True):
            lines.append(f"| {r['run']} | {t} | {vs:.2f} | {v:.2f} | {e:.3f} | {g:.1f} |")
        lines.append(f"| {r['run']} | mean | | | {np.mean(r['vel_err']):.3f} | {r['score']:.2f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Measure every run given, print the table and the eval-file checks, optionally write JSON."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("items", nargs="+", metavar="RUN | eval.KEY=VALUE",
                    help="run folders (with checkpoints) of cheetah_vel runs, and eval settings that replace "
                         "the runs' own (e.g. eval.episodes=5)")
    ap.add_argument("--checkpoint", default="last", help="checkpoint to evaluate (default: last)")
    ap.add_argument("--data-dir", default=None, help="data folder (default: the run's data_dir)")
    ap.add_argument("--json", default=None, help="also write the results to this JSON file")
    args = ap.parse_args(argv)
    runs = [a for a in args.items if "=" not in a]
    overrides = [a for a in args.items if "=" in a]
    results = [measure(r, args.checkpoint, overrides, args.data_dir) for r in runs]
    print(table(results))
    print_checks(results)
    if args.json:
        from lpdt.utils import atomic_write_json

        atomic_write_json(args.json, {"results": results})


if __name__ == "__main__":
    main()
