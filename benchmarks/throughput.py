"""Throughput benchmarks, each side by side with the naive way in the same run.

    .venv/bin/python benchmarks/throughput.py [--quick]

1. batch sampler: vectorised index arithmetic vs a Python loop per sample (Prompt-DT's way);
2. evaluation: one batched forward for all envs per step vs one forward per env per step;
3. training steps/s of Prompt-DT (scratch) and LPDT (SmolLM2-135M, first N layers, LoRA).

Synthetic point_robot-shaped data (45 tasks × 100 episodes × 20 steps), so no collection is needed.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
os.environ.setdefault("HF_HUB_OFFLINE", "1")

from tests.conftest import make_episodes  # noqa: E402

from lpdt.config import make_config  # noqa: E402
from lpdt.data.arrays import returns_to_go
from lpdt.envs import get_family  # noqa: E402
from lpdt.envs.rollout import run_batched
from lpdt.methods.dt.losses import total_loss  # noqa: E402
from lpdt.methods.dt.policy import DTPolicy, prompt_window  # noqa: E402
from lpdt.methods.dt.prompt_dt import PromptDT  # noqa: E402
from lpdt.methods.dt.sampler import PromptBatchSampler  # noqa: E402


def naive_sample(eps, prompts, tasks, K, Kp, bpt, norm, scale, rng):
    """Prompt-DT's original style: a Python loop over samples, slicing and padding each."""
    out = {k: [] for k in ("states", "actions", "rtg", "timesteps", "mask", "prompt_states")}
    for t in tasks:
        for _ in range(bpt):
            ep = eps[t][rng.integers(len(eps[t]))]
            si = rng.integers(len(ep.rewards))
            s = ep.observations[si:si + K]
            n = len(s)
            pad = K - n
            out["states"].append(np.concatenate([np.zeros((pad, s.shape[1])), (s - norm.mean) / norm.std]))
            out["actions"].append(np.concatenate([np.zeros((pad, ep.actions.shape[1])), ep.actions[si:si + K]]))
            out["rtg"].append(np.concatenate([np.zeros(pad), returns_to_go(ep.rewards)[si:si + K] / scale]))
            out["timesteps"].append(np.concatenate([np.zeros(pad), np.arange(si, si + n)]))
            out["mask"].append(np.concatenate([np.zeros(pad), np.ones(n)]))
            pe = prompts[t][rng.integers(len(prompts[t]))]
            ps = rng.integers(len(pe.rewards) - Kp + 1)
            out["prompt_states"].append(pe.observations[ps:ps + Kp])
    return {k: np.stack(v) for k, v in out.items()}


def timeit(fn, n):
    fn()
    t = time.perf_counter()
    for _ in range(n):
        fn()
    return (time.perf_counter() - t) / n


def bench_sampler(quick):
    tasks = list(range(45))
    eps = make_episodes(tasks, n_eps=100, T=20, obs_dim=2, act_dim=2)
    prompts = make_episodes(tasks, n_eps=5, T=20, obs_dim=2, act_dim=2, seed=1)
    s = PromptBatchSampler(eps, prompts, tasks, context_len=20, prompt_len=5, batch_per_task=8, rtg_scale=10.0)
    rng = np.random.default_rng(0)
    n = 5 if quick else 30
    fast = timeit(s.sample, n)
    slow = timeit(lambda: naive_sample(eps, prompts, tasks, 20, 5, 8, s.norm, 10.0, rng), n)
    print(f"| sampler, batch {s.batch_size} | {1e3 * fast:.2f} ms | {1e3 * slow:.2f} ms (loop per sample) "
          f"| {slow / fast:.1f}x |")


class PerEnvPolicy(DTPolicy):
    """The naive evaluation: the same policy, but one model forward per env per step."""

    def act(self, obs, t):
        full = self.prompt
        outs = []
        for i in range(obs.shape[0]):
            self.prompt = {k: v[i:i + 1] for k, v in full.items()}
            sub = DTPolicy.__new__(DTPolicy)
            sub.__dict__.update(self.__dict__)
            sub.states, sub.actions, sub.rtg = self.states[i:i + 1], self.actions[i:i + 1], self.rtg[i:i + 1]
            outs.append(DTPolicy.act(sub, obs[i:i + 1], t))
        self.prompt = full
        self.t = t
        return np.concatenate(outs)


def bench_eval(quick):
    fam = get_family("point_robot")
    cfg = make_config(overrides=["model.embed_dropout=0.0"])
    torch.manual_seed(0)
    model = PromptDT(cfg.model, 2, 2, 20, 45, action_high=torch.tensor([0.1, 0.1])).eval()
    eps = make_episodes(fam.test_tasks, n_eps=1, T=20, obs_dim=2, act_dim=2)
    episodes = 4 if quick else 20
    rng = np.random.default_rng(0)
    prompts = [prompt_window(eps[t][0], 5, rng) for t in fam.test_tasks for _ in range(episodes)]
    from lpdt.data.arrays import StateNorm

    norm = StateNorm(np.zeros(2, np.float32), np.ones(2, np.float32))
    times = {}
    for name, cls in (("batched", DTPolicy), ("per-env", PerEnvPolicy)):
        pol = cls(model, prompts, norm, 10.0, 0.0, 20, 20, 2)
        t = time.perf_counter()
        r = run_batched(fam, fam.test_tasks, episodes, pol, seed=0)
        times[name] = time.perf_counter() - t
        times[name + "_ret"] = r.score
    assert abs(times["batched_ret"] - times["per-env_ret"]) < 1e-3, "both must compute the same rollout"
    n = len(prompts)
    print(f"| eval rollout, {n} envs × 20 steps | {times['batched']:.2f} s | {times['per-env']:.2f} s "
          f"(forward per env) | {times['per-env'] / times['batched']:.1f}x |")


def bench_train(quick, layers):
    tasks = list(range(45))
    eps = make_episodes(tasks, n_eps=20, T=20, obs_dim=2, act_dim=2)
    rows = [("Prompt-DT scratch 3×128", ["model.backbone.kind=scratch"], 8)]
    for n in layers:
        rows.append((f"LPDT SmolLM2 {n} layer(s), LoRA", ["model.backbone.kind=pretrained",
                     f"model.backbone.n_layers_keep={n}"], 1))
    for name, ov, bpt in rows:
        cfg = make_config(overrides=ov + [f"train.batch_per_task={bpt}", "model.reg=classifier"])
        s = PromptBatchSampler(eps, eps, tasks, context_len=20, prompt_len=5, batch_per_task=bpt, rtg_scale=10.0)
        model = PromptDT(cfg.model, 2, 2, 20, 45, action_high=torch.tensor([0.1, 0.1]))
        opt = torch.optim.AdamW([p for p in model.parameters() if p.requires_grad], lr=1e-4)

        def step(s=s, model=model, cfg=cfg, opt=opt):
            b = s.sample_torch()
            loss, _ = total_loss(model(b), b, cfg.model)
            opt.zero_grad()
            loss.backward()
            opt.step()

        dt = timeit(step, 2 if quick else 10)
        print(f"| train step: {name}, batch {s.batch_size} | {dt:.3f} s/step | {1 / dt:.1f} steps/s | |")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="fewer repetitions")
    ap.add_argument("--lm-layers", default="1,2", help="SmolLM2 layer counts to time (comma-separated; '' skips)")
    a = ap.parse_args()
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads\n")
    print("| what | lpdt | naive | ratio |\n|---|---|---|---|")
    bench_sampler(a.quick)
    bench_eval(a.quick)
    bench_train(a.quick, [int(x) for x in a.lm_layers.split(",") if x])


if __name__ == "__main__":
    main()
