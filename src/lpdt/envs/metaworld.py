"""Meta-World ML1 task families: ``reach`` and ``ml1/<task>`` (docs/design.md, §5).

Tasks come from Meta-World 3.x's ML1 benchmark built with a fixed seed,
``metaworld.ML1(task_name, seed=ML1_SEED)``: task id ``i`` is
``train_tasks[i]`` (ML1 has 50 of them), set on the env with ``set_task``.
We never use Meta-World's random-task wrappers, so a task keeps its goal (and
its initial object position) across resets, and different ids give different
goals. Everything else is Meta-World's own: the 39-dim observation (hand xyz,
gripper opening, object poses, the same of the previous step, then the goal,
which ML1 hides as zeros), the 4-dim action in [-1, 1] and the reward.
Episodes last 500 steps (``max_path_length``) and never terminate early.

* ``ml1/<task>`` (e.g. ``ml1/pick-place-v3``, any name in ``metaworld.ML1.ENV_NAMES``):
  50 tasks, train 0-44 / test 45-49, rtg scale 500, eval target 5000;
* ``reach``: ``ml1/reach-v3`` under the paper's split, train 0-14 / test 15-19.

``task_params(i)`` is ``{"goal": [x, y, z]}``, the env's target position.
"""

from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import gymnasium as gym
import metaworld
import numpy as np
from gymnasium.spaces import Box

from lpdt.envs.base import TaskFamily
from lpdt.errors import ConfigError

ML1_SEED = 1234
N_TASKS = 50
MAX_STEPS = 500
OBS_DIM = 39
ACT_DIM = 4


def ml1_task_names() -> list[str]:
    """Every Meta-World 3.x task name that ML1 accepts (``reach-v3``, ``pick-place-v3`` ...)."""
    return sorted(metaworld.ML1.ENV_NAMES)


def check_task_name(task_name: str) -> None:
    """Raise a clear ``ConfigError`` (a ``ValueError``) for a name that is not an ML1 task."""
    if task_name not in metaworld.ML1.ENV_NAMES:
        raise ConfigError(
            f"unknown Meta-World ML1 task {task_name!r}; known tasks: {', '.join(ml1_task_names())}"
        )


@functools.cache
def _benchmark(task_name: str, seed: int = ML1_SEED) -> metaworld.ML1:
    """The ML1 benchmark of ``task_name`` (about a second to build; cached per process)."""
    check_task_name(task_name)
    return metaworld.ML1(task_name, seed=seed)


class MetaWorldML1Env(gym.Env):
    """One fixed ML1 task: ``train_tasks[task_id]`` of ``ML1(task_name, seed=ML1_SEED)``."""

    def __init__(self, task_name: str = "reach-v3", task_id: int = 0, render_mode: str | None = None) -> None:
        super().__init__()
        bench = _benchmark(task_name)
        tasks = bench.train_tasks
        if not 0 <= int(task_id) < len(tasks):
            raise ValueError(f"ml1/{task_name} task_id must be in 0..{len(tasks) - 1}, got {task_id}")
        self.task_name = task_name
        self.task_id = int(task_id)
        self._env = bench.train_classes[task_name](render_mode=render_mode)
        self._env.max_path_length = MAX_STEPS
        self._env.set_task(tasks[self.task_id])
        self.metadata = dict(self._env.metadata)
        self.render_mode = render_mode
        inner_obs = self._env.sawyer_observation_space
        self.observation_space = Box(inner_obs.low, inner_obs.high, shape=(OBS_DIM,), dtype=np.float64)
        self.action_space = Box(-1.0, 1.0, shape=(ACT_DIM,), dtype=np.float32)
        # the target is placed at reset; one reset fixes it for the task's lifetime
        self._env.reset()
        self.goal = np.asarray(self._env._target_pos, dtype=np.float64).copy()

    def _obs(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        return np.clip(obs, self.observation_space.low, self.observation_space.high)

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Back to the task's fixed initial state (``seed`` only seeds ``np_random``)."""
        super().reset(seed=seed)
        if seed is not None:
            self._env.seed(seed)
        obs, info = self._env.reset()
        return self._obs(obs), {**info, "goal": self.goal.copy(), "task_id": self.task_id}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One Meta-World step; ``truncated`` is True at the 500th step, ``terminated`` never."""
        obs, reward, _, truncated, info = self._env.step(np.asarray(action, dtype=np.float32))
        return self._obs(obs), float(reward), False, bool(truncated), info

    def render(self) -> Any:
        """Meta-World's own rendering (needs ``render_mode`` at construction)."""
        return self._env.render()

    def close(self) -> None:
        """Release the MuJoCo renderer, if any."""
        self._env.close()


class ML1Family(TaskFamily):
    """An ML1 task as a family: 50 goals, train 0-44 / test 45-49, 500 steps, rtg 500, target 5000."""

    env_id = "lpdt/ML1-v0"
    obs_dim = OBS_DIM
    act_dim = ACT_DIM
    max_episode_steps = MAX_STEPS
    rtg_scale = 500.0
    eval_target = 5000.0
    train_tasks = list(range(45))
    test_tasks = list(range(45, 50))
    #: Meta-DT's configs give no clear SAC budget for Meta-World; 1M is the usual per-task figure
    sac_steps = 1_000_000
    n_tasks = N_TASKS

    def __init__(self, task_name: str) -> None:
        check_task_name(task_name)
        self.task_name = task_name
        self.name = f"ml1/{task_name}"
        self._goals: dict[int, list[float]] | None = None

    def make_env(self, task_id: int, **kwargs: Any) -> gym.Env:
        """A fresh env of task ``task_id`` (500-step time limit included)."""
        self.check_task(task_id)
        return gym.make(self.env_id, task_name=self.task_name, task_id=task_id, **kwargs)

    def _all_goals(self) -> dict[int, list[float]]:
        if self._goals is None:
            bench = _benchmark(self.task_name)
            env = bench.train_classes[self.task_name]()
            env.max_path_length = MAX_STEPS
            goals = {}
            for t in self.all_tasks:
                env.set_task(bench.train_tasks[t])
                env.reset()
                goals[t] = [float(x) for x in env._target_pos]
            env.close()
            self._goals = goals
        return self._goals

    def seeded_task_params(self, task_id: int) -> dict[str, Any]:
        """``{"goal": [x, y, z]}``, the task's target position."""
        return {"goal": list(self._all_goals()[int(task_id)])}

    def with_tasks_file(self, path: str | Path) -> TaskFamily:
        """Not supported: an ML1 task is a whole Meta-World ``Task`` (object and goal), fixed by ML1's seed."""
        raise ConfigError(
            f"family {self.name!r} takes its tasks from metaworld.ML1({self.task_name!r}, seed={ML1_SEED}), "
            f"not from a file; leave family_tasks empty (got {str(path)!r})"
        )

    def describe(self) -> dict[str, Any]:
        """The base description plus the ML1 task name and seed."""
        return {**super().describe(), "ml1_task": self.task_name, "ml1_seed": ML1_SEED}


class ReachFamily(ML1Family):
    """``ml1/reach-v3`` under the paper's split: 20 goals, train 0-14 / test 15-19."""

    env_id = "lpdt/Reach-v0"
    train_tasks = list(range(15))
    test_tasks = list(range(15, 20))
    n_tasks = 20

    def __init__(self) -> None:
        super().__init__("reach-v3")
        self.name = "reach"
