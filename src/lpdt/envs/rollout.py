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
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol

import gymnasium as gym
import numpy as np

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
    on_step: Callable[[], None] | None = None,
) -> RolloutResult:
    """Roll ``policy`` out on ``episodes`` episodes of every task, all envs stepped together.

    ``vector_env="async"`` steps the envs in parallel subprocesses instead of one after another
    (same seeds, same returns). Once an env terminates or truncates, its later rewards are masked
    out (the async envs keep being stepped until all have ended) and its observation is frozen.
    ``recorder`` (:class:`lpdt.eval.video.EpisodeRecorder`) records episode 0 of every task: those
    envs are made for rendering and reported after each step (the envs are then stepped in-process;
    rendering changes no return). ``on_step()`` is called after each step of the envs (all of them at once):
    a progress bar's hook; it changes nothing.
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
            if on_step is not None:
                on_step()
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


