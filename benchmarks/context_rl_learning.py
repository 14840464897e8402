"""Do CORRO and CSRO learn Point-robot? A short run of each on scripted data, against random and expert.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/context_rl_learning.py [--methods corro csro] [--json OUT]

The data are in memory, no collection: per task, 10 episodes of a noisy scripted expert (the action toward the
goal, clipped to the ±0.1 box, plus N(0, 0.05²) noise) and 2 noiseless prompt episodes; the real Point-robot env
evaluates (5 test tasks x 5 episodes, eval seed 0). Each method trains with its CPU preset
(``configs/cpu/point_robot_<method>.yaml``) and the overrides below — small networks and batches, so that a run
takes minutes on a CPU:

- CORRO: γ 0.9, Adam 1e-3, meta-batch 8 x 64, 300 CVAE + 1000 encoder steps, 3000 SAC updates;
- CSRO: BRAC on (reward scale 5, γ 0.9), networks 64 wide, meta-batch 8 x 64, context 64, Adam 1e-3, 1500
  updates. (Its reference's Point-robot setting, plain SAC without the behaviour penalty, moves *away* from the
  goals on this narrow data in a run of this length: -38.6 against the random policy's -16.3.)

A method passes when it closes at least 35 % of the gap between the random policy and the expert data
(exit status 1 otherwise). It is a learning check of the whole wiring (encoder, context, critic, actor,
evaluation) at a budget far below the references', not a result to compare with theirs.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import numpy as np
import torch

import lpdt.eval.evaluate as ev
import lpdt.train.loop as loop
from lpdt.config import make_config, replace
from lpdt.data.storage import Episode
from lpdt.envs import get_family
from lpdt.runs import load_run

SETTINGS = {
    "corro": ["model.corro.cvae_steps=300", "model.corro.encoder_steps=1000", "model.corro.lr=1e-3",
              "model.corro.gamma=0.9", "model.corro.meta_batch=8", "model.corro.batch_size=64", "train.steps=3000"],
    "csro": ["model.csro.hidden=[64,64]", "model.csro.encoder_hidden=[64,64]", "model.csro.club_hidden=[64]",
             "model.csro.meta_batch=8", "model.csro.batch_size=64", "model.csro.context_batch=64", "model.csro.lr=1e-3",
             "model.csro.brac=true", "model.csro.reward_scale=5", "train.steps=1500"],
}
PASS_FRACTION = 0.35


def scripted_episodes(task: int, n: int, noise: float, rng: np.random.Generator) -> list[Episode]:
    """``n`` Point-robot episodes of the scripted expert (toward the goal, ±0.1 box) with action noise."""
    env = get_family("point_robot").make_env(task)
    out = []
    for _ in range(n):
        obs, info = env.reset(seed=int(rng.integers(2**31)))
        goal = info["goal"]
        states, actions, rewards = [], [], []
        for _t in range(20):
            a = np.clip(np.clip(goal - obs, -0.1, 0.1) + rng.normal(0, noise, 2), -0.1, 0.1).astype(np.float32)
            states.append(obs)
            actions.append(a)
            obs, r, *_ = env.step(a)
            rewards.append(r)
        out.append(Episode(np.array(states, np.float32), np.array(actions), np.array(rewards, np.float32), task,
                           last_observation=np.asarray(obs, np.float32)))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--methods", nargs="+", default=["corro", "csro"], choices=sorted(SETTINGS))
    ap.add_argument("--json", type=Path, default=None, help="write the results here")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    eps = {t: scripted_episodes(t, 10, 0.05, rng) for t in range(50)}
    prompts = {t: scripted_episodes(t, 2, 0.0, rng) for t in range(50)}
    loop.load_episodes = lambda d, f, q, ts, r=1.0: {int(t): eps[int(t)] for t in ts}  # in-memory data
    loop.load_prompts = ev.load_prompts = lambda d, f, ts: {int(t): prompts[int(t)] for t in ts}
    loop.check_task_params = ev.check_task_params = lambda *a, **k: None
    fam = get_family("point_robot")
    random = ev.random_reference(fam, 5, (0,))["mean"]
    expert = float(np.mean([e.ret for t in fam.test_tasks for e in prompts[t]]))
    results, ok = {"random": random, "expert_data": expert, "threads": torch.get_num_threads(), "methods": {}}, True
    with tempfile.TemporaryDirectory() as tmp:
        for m in args.methods:
            cfg = make_config(f"configs/cpu/point_robot_{m}.yaml",
                              [f"runs_dir={tmp}", f"name={m}", "train.log_every=500", "train.ckpt_every=100000",
                               *SETTINGS[m]])
            tic = time.perf_counter()
            run, model = loop.fit(cfg, progress=False)
            train_s = time.perf_counter() - tic
            model.eval()
            _, saved, info = load_run(run)
            ret = ev.evaluate_model(model, saved, info, replace(saved.eval, episodes=5, seeds=(0,)))["mean"]
            frac = (ret - random) / (expert - random)
            ok &= frac >= PASS_FRACTION
            results["methods"][m] = {"return": ret, "gap_closed": frac, "train_s": train_s, "overrides": SETTINGS[m]}
            print(f"{m}: return {ret:.2f} (random {random:.2f}, expert data {expert:.2f}: {100 * frac:.0f} % of the "
                  f"gap; pass at {100 * PASS_FRACTION:.0f} %), trained in {train_s:.0f} s")
    if args.json:
        args.json.write_text(json.dumps(results, indent=1))
    raise SystemExit(0 if ok else 1)


if __name__ == "__main__":
    main()
