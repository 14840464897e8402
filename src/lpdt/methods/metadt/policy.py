"""Meta-DT at test time: the policy (representation from the agent's own transitions) and its prompts.

Test-time data of each mode (``model.metadt.prompt``; docs/fidelity.md):

- ``complementary`` (few-shot, method ``meta-dt``): per test task and eval seed, one random episode of
  the test task's **prompt set** (lpdt's few expert demonstrations, as for Prompt-DT and LPDT); the
  world model scores its K*-step windows and the highest-error one (``select=max``; or one drawn ∝
  error) is the prompt of every episode of that task. Plus, at every step, the agent's own last h
  transitions of the current episode, which the frozen encoder turns into z_t.
- ``none`` (zero-shot, method ``meta-dt-zero-shot``): no prompt; only the agent's own last h
  transitions of the current episode. No demonstration of the test task is used.

- ``complementary`` with ``eval.metadt_prompt_source=own`` (Meta-DT's code's test-time data): no
  demonstration; first ``eval.metadt_own_episodes`` prompt-free episodes per test task (batched), then
  one of the best 3 of them by return gives the complementary window; these online episodes are
  reported as ``online_episodes_used``. (Meta-DT's code keeps such rollouts across all evaluations
  during training; lpdt spends a fixed, reported budget per evaluation instead.)

:class:`MetaDTPolicy` keeps :class:`~lpdt.methods.dt.policy.DTPolicy`'s per-env history and adds the
rewards, so each step's ``hist_*`` (the h transitions before it) can be built: one batched forward
per env step for every task × episode, like every other policy.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
import torch

from lpdt.config import Config, EvalConfig
from lpdt.data.arrays import StateNorm, to_torch
from lpdt.data.storage import Episode
from lpdt.envs.base import TaskFamily
from lpdt.envs.rollout import run_batched
from lpdt.methods.dt.learner import resolve_prompt_form
from lpdt.methods.dt.policy import DTPolicy
from lpdt.methods.dt.sampler import window_at
from lpdt.methods.metadt.model import history_offsets, select_start
from lpdt.methods.metadt.sampler import episode_errors


class MetaDTPolicy(DTPolicy):
    """Meta-DT inference: every trajectory step carries its h previous transitions; prompt only in few-shot."""

    def __init__(self, *args: object, horizon: int, use_prompt: bool = True, **kwargs: object) -> None:
        """DTPolicy's arguments; ``horizon``: h; ``use_prompt`` False: zero-shot (the prompts are ignored)."""
        super().__init__(*args, **kwargs)
        self.h = int(horizon)
        if not use_prompt:
            self.prompt = {}

    def reset(self, n: int) -> None:
        super().reset(n)
        self.rewards = np.zeros((n, self.T), np.float32)
        self.raw_obs = np.zeros((n, self.T, self.norm.mean.shape[0]), np.float32)

    def record(self, obs: np.ndarray, t: int) -> None:
        super().record(obs, t)
        self.raw_obs[:, t] = obs

    def episodes(self, tasks: Sequence[int]) -> list[Episode]:
        """Env i's trajectory so far as an Episode (task ``tasks[i]``; every step up to the last one acted)."""
        T = self.t + 1
        return [Episode(self.raw_obs[i, :T].copy(), self.actions[i, :T].copy(), self.rewards[i, :T].copy(), int(task))
                for i, task in enumerate(tasks)]

    def observe(self, rewards: np.ndarray) -> None:
        self.rewards[:, self.t] = rewards
        super().observe(rewards)

    def histories(self, t: int) -> dict[str, torch.Tensor]:
        """``hist_* [N, K, h, ...]`` of the window's steps t-K+1 .. t (zeros before step 0)."""
        steps = np.arange(t - self.K + 1, t + 1)  # [K]
        idx = steps[:, None] + history_offsets(self.h)[None, :]  # [K, h]
        ok = (idx >= 0) & (steps[:, None] >= 0)  # [K, h]
        ci = np.clip(idx, 0, None)
        m = ok[None, :, :, None].astype(np.float32)  # [1, K, h, 1]
        out = {
            "hist_states": self.states[:, ci] * m,  # [N, K, h, obs]
            "hist_actions": self.actions[:, ci] * m,  # [N, K, h, act]
            "hist_rewards": self.rewards[:, ci][..., None] * m,  # [N, K, h, 1]
        }
        return to_torch(out, self.device)

    def context(self, t: int) -> dict[str, torch.Tensor]:
        batch = super().context(t)
        batch.update(self.histories(t))
        return batch

    @torch.inference_mode()
    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        self.record(obs, t)
        action = self.model(self.context(t), with_reg=False)["action"][:, -1].float().cpu().numpy()  # [N, act]
        self.actions[:, t] = action
        return action


def blank_window(length: int, obs_dim: int, act_dim: int) -> dict[str, np.ndarray]:
    """An all-padding prompt window (zero-shot: the policy drops the prompt anyway)."""
    return {"states": np.zeros((length, obs_dim), np.float32), "actions": np.zeros((length, act_dim), np.float32),
            "rtg": np.zeros(length, np.float32), "timesteps": np.zeros(length, np.int64),
            "mask": np.zeros(length, np.int64)}


def complementary_prompts(
    model: torch.nn.Module, cfg: Config, norm: StateNorm, prompts: Mapping[int, Sequence[Episode]],
    tasks: Sequence[int], rng: np.random.Generator, device: torch.device | str = "cpu",
) -> dict[int, dict[str, np.ndarray]]:
    """Per test task: the complementary window of a random prompt-set episode (few-shot), or a blank one."""
    m, Kp = cfg.model.metadt, cfg.model.prompt_len
    out = {}
    for t in tasks:
        ep = prompts[t][int(rng.integers(len(prompts[t])))]
        if m.prompt == "none":
            out[t] = blank_window(Kp, ep.observations.shape[1], ep.actions.shape[1])
            continue
        err = episode_errors(model.world, ep, norm, m.horizon, m.state_weight, device)
        out[t] = window_at(ep, select_start(err, Kp, m.horizon, m.select, rng), Kp, resolve_prompt_form(cfg.model)[0])
    return out


def own_rollout_prompts(
    model: torch.nn.Module, cfg: Config, ecfg: EvalConfig, fam: TaskFamily, norm: StateNorm, rtg_scale: float,
    target: float | np.ndarray, tasks: Sequence[int], rng: np.random.Generator, seed: int,
    device: torch.device | str = "cpu",
) -> tuple[dict[int, dict[str, np.ndarray]], int]:
    """Meta-DT's code's test-time prompts: prompt-free rollouts on each test task, then the complementary
    window of one of its 3 best episodes. Returns the windows and the online episodes spent."""
    m, Kp, n = cfg.model.metadt, cfg.model.prompt_len, ecfg.metadt_own_episodes
    blank = blank_window(Kp, fam.obs_dim, fam.act_dim)
    tgt = target if np.ndim(target) == 0 else np.repeat(np.asarray(target), n)  # per task -> per env
    pol = MetaDTPolicy(model, [blank] * (len(tasks) * n), norm, rtg_scale, tgt, cfg.model.context_len,
                       fam.max_episode_steps, fam.act_dim, device, horizon=m.horizon, use_prompt=False)
    res = run_batched(fam, tasks, n, pol, seed + 1_000_003, vector_env=ecfg.vector_env)  # its own env seeds
    eps = pol.episodes([t for t in tasks for _ in range(n)])
    out = {}
    for k, t in enumerate(tasks):
        mine = eps[k * n: (k + 1) * n]
        best = np.argsort(-res.returns[k], kind="stable")[:3]
        ep = mine[int(best[int(rng.integers(len(best)))])]
        err = episode_errors(model.world, ep, norm, m.horizon, m.state_weight, device)
        out[t] = window_at(ep, select_start(err, Kp, m.horizon, m.select, rng), Kp, resolve_prompt_form(cfg.model)[0])
    return out, len(tasks) * n
