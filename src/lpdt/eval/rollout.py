"""Batched evaluation on unseen tasks (docs/design.md, §5).

Every (test task, episode) pair gets its own env; all of them are stepped
together and the policy makes **one** batched model forward per environment
step for all of them. A policy is anything with ``reset(n)`` and
``act(obs [N, obs_dim], t) -> actions [N, act_dim]`` plus ``observe(rewards)``.
The envs are stepped one after another here, or in parallel subprocesses with
``gymnasium.vector.AsyncVectorEnv`` (``vector_env="async"``, config ``eval.vector_env``).
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import gymnasium as gym
import numpy as np
import torch

from lpdt.data.sampler import StateNorm, model_inputs, prompt_start, window_at
from lpdt.data.storage import Episode
from lpdt.envs.base import TaskFamily

if TYPE_CHECKING:
    from lpdt.eval.video import EpisodeRecorder


class Policy(Protocol):
    def reset(self, n: int) -> None: ...
    def act(self, obs: np.ndarray, t: int) -> np.ndarray: ...
    def observe(self, rewards: np.ndarray) -> None: ...


@dataclass
class RolloutResult:
    """Returns ``[n_tasks, episodes]`` of one batched rollout."""

    tasks: list[int]
    returns: np.ndarray

    def per_task(self) -> dict[int, float]:
        return {t: float(r) for t, r in zip(self.tasks, self.returns.mean(1), strict=True)}

    @property
    def score(self) -> float:
        """Mean return over test tasks (each task's mean over its episodes)."""
        return float(self.returns.mean(1).mean())


VECTOR_ENVS = ("sync", "async")
"""Ways to step the envs of :func:`run_batched` (``eval.vector_env``)."""


def _async_envs(family: TaskFamily, tasks: list[int], episodes: int) -> gym.vector.AsyncVectorEnv:
    """One subprocess per (task, episode) env, without autoreset: an env that ends stays ended."""
    fns = [functools.partial(family.make_env, t) for t in tasks for _ in range(episodes)]
    return gym.vector.AsyncVectorEnv(fns, autoreset_mode=gym.vector.AutoresetMode.DISABLED)


def run_batched(
    family: TaskFamily, tasks: Sequence[int], episodes: int, policy: Policy, seed: int,
    vector_env: str = "sync", recorder: EpisodeRecorder | None = None,
) -> RolloutResult:
    """Roll ``policy`` out on ``episodes`` episodes of every task, all envs stepped together.

    ``vector_env="async"`` steps the envs in parallel subprocesses instead of one after another
    (same seeds, same returns). Once an env terminates or truncates, its later rewards are masked
    out (the async envs keep being stepped until all have ended) and its observation is frozen.
    ``recorder`` (:class:`lpdt.eval.video.EpisodeRecorder`) records episode 0 of every task: those
    envs are made for rendering and reported after each step (the envs are then stepped in-process;
    rendering changes no return).
    """
    if vector_env not in VECTOR_ENVS:
        raise ValueError(f"vector_env must be one of {', '.join(VECTOR_ENVS)}, got {vector_env!r}")
    tasks = [int(t) for t in tasks]
    n = len(tasks) * episodes  # env i: task i // episodes
    seeds = [seed * 100_003 + i for i in range(n)]
    recorded = set(recorder.select(tasks, episodes)) if recorder is not None else set()  # env indices
    venv = _async_envs(family, tasks, episodes) if vector_env == "async" and not recorded else None
    envs = [family.make_env(t, **(recorder.env_kwargs() if i in recorded else {}))  # type: ignore[union-attr]
            for i, t in enumerate(t for t in tasks for _ in range(episodes))] if venv is None else []
    if venv is None:
        obs = np.stack([env.reset(seed=s)[0] for s, env in zip(seeds, envs, strict=True)]).astype(np.float32)
        for i in sorted(recorded):
            recorder.capture(i, envs[i], -1, obs[i], 0.0)  # type: ignore[union-attr]
    else:
        obs = np.asarray(venv.reset(seed=seeds)[0], dtype=np.float32)  # [N, obs]
    policy.reset(n)
    ret = np.zeros(n, dtype=np.float64)
    active = np.ones(n, dtype=bool)
    try:
        for t in range(family.max_episode_steps):
            actions = policy.act(obs, t)  # [N, act]
            rewards = np.zeros(n, dtype=np.float32)
            if venv is None:
                for i in np.flatnonzero(active):
                    o, r, term, trunc, _ = envs[i].step(actions[i])
                    obs[i] = o
                    rewards[i] = r
                    if i in recorded:
                        recorder.capture(i, envs[i], t, obs[i], float(r))  # type: ignore[union-attr]
                    if term or trunc:
                        active[i] = False
            else:
                o, r, term, trunc, _ = venv.step(np.asarray(actions))
                obs[active] = o[active]
                rewards[active] = r[active]
                active &= ~(np.asarray(term) | np.asarray(trunc))
            ret += rewards
            policy.observe(rewards)
            if not active.any():
                break
    finally:
        for env in envs:
            env.close()
        if venv is not None:
            venv.close()
    return RolloutResult(tasks, ret.reshape(len(tasks), episodes))


class RandomPolicy:
    """Uniform random actions in the action space (a reference row of every table)."""

    def __init__(self, low: np.ndarray, high: np.ndarray, seed: int) -> None:
        self.low, self.high = low, high
        self.rng = np.random.default_rng(seed)

    def reset(self, n: int) -> None:
        self.n = n

    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        return self.rng.uniform(self.low, self.high, size=(self.n, len(self.low))).astype(np.float32)

    def observe(self, rewards: np.ndarray) -> None:
        pass


def prompt_window(
    ep: Episode, length: int, rng: np.random.Generator, rtg: str = "episode", window: str = "random"
) -> dict[str, np.ndarray]:
    """A ``length``-step prompt window of a prompt episode (left-padded): ``window`` random or at the
    episode's end, with the episode's or the window's own returns-to-go (``rtg``), as the training
    sampler draws them (:func:`lpdt.data.sampler.prompt_start`, :func:`~lpdt.data.sampler.window_at`)."""
    T = len(ep.rewards)
    if window == "random":  # one integer draw, as before the option existed (evaluations stay reproducible)
        start = int(rng.integers(0, T - min(length, T) + 1))
    else:
        start = int(prompt_start(np.array([T]), length, window, rng)[0])
    return window_at(ep, start, length, rtg)


class DTPolicy:
    """Decision-transformer policy: keeps each env's history and acts from the last K steps.

    ``prompts[i]`` is env i's prompt (from :func:`prompt_window`). The return-to-go starts
    at ``target`` (a number, or one per env ``[N]``) and each reward is subtracted from it (DT's
    conditioning).
    """

    def __init__(
        self, model: torch.nn.Module, prompts: list[dict[str, np.ndarray]], norm: StateNorm,
        rtg_scale: float, target: float | np.ndarray, context_len: int, max_steps: int, act_dim: int,
        device: torch.device | str = "cpu",
    ) -> None:
        self.model, self.norm, self.scale = model, norm, float(rtg_scale)
        # one initial return-to-go for all envs, or one per env ([N]: eval.target=dataset_max)
        self.target = np.asarray(target, np.float32) if np.ndim(target) else float(target)
        self.K, self.T, self.act_dim = int(context_len), int(max_steps), act_dim
        self.device = torch.device(device)
        s = {k: np.stack([p[k] for p in prompts]) for k in prompts[0]}  # each [N, K*, ...]
        inputs = model_inputs(s["states"], s["actions"], s["rtg"], np.minimum(s["timesteps"], max_steps - 1),
                              s["mask"], norm, self.scale)
        self.prompt = {f"prompt_{k}": torch.from_numpy(np.ascontiguousarray(v)).to(self.device)
                       for k, v in inputs.items()}

    def reset(self, n: int) -> None:
        obs_dim = self.norm.mean.shape[0]
        self.states = np.zeros((n, self.T, obs_dim), np.float32)  # normalised
        self.actions = np.zeros((n, self.T, self.act_dim), np.float32)
        self.rtg = np.zeros((n, self.T + 1), np.float32)
        self.rtg[:, 0] = self.target / self.scale
        self.t = 0

    def _window(self, x: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
        """Last K steps up to and including t, left-padded: ``[N, K, ...]`` and mask ``[K]``."""
        idx = np.arange(t - self.K + 1, t + 1)  # [K]
        mask = idx >= 0
        out = x[:, np.clip(idx, 0, None)]
        out[:, ~mask] = 0
        return out, mask

    def record(self, obs: np.ndarray, t: int) -> None:
        """Store step t's observations ``[N, obs]`` (normalised with the training tasks' statistics)."""
        self.t = t
        self.states[:, t] = self.norm.apply(obs)

    @torch.inference_mode()
    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        self.record(obs, t)
        batch = self.context(t)
        action = self.model(batch, with_reg=False)["action"][:, -1].float().cpu().numpy()  # [N, act]
        self.actions[:, t] = action
        return action

    def context(self, t: int) -> dict[str, torch.Tensor]:
        """The model input at step t: the prompt and the last K steps of every env's history."""
        n = self.states.shape[0]
        s, mask = self._window(self.states, t)  # [N, K, obs]
        a, _ = self._window(self.actions, t)  # [N, K, act]; a_t itself is still 0 (unused: causal)
        r, _ = self._window(self.rtg[:, : self.T], t)  # [N, K]
        steps = np.arange(t - self.K + 1, t + 1)
        batch = {
            "states": torch.from_numpy(s),
            "actions": torch.from_numpy(a),
            "rtg": torch.from_numpy(r)[..., None],
            "timesteps": torch.from_numpy(np.broadcast_to(np.where(mask, steps, 0), (n, self.K)).copy()),
            "mask": torch.from_numpy(np.broadcast_to(mask, (n, self.K)).astype(np.int64).copy()),
        }
        batch = {k: v.to(self.device) for k, v in batch.items()}
        batch.update(self.prompt)
        return batch

    def observe(self, rewards: np.ndarray) -> None:
        self.rtg[:, self.t + 1] = self.rtg[:, self.t] - rewards / self.scale
