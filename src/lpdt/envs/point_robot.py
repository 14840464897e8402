"""Point-robot navigation (Meta-DT's protocol; docs/design.md, §5).

A point starts at the origin of the plane and must reach a goal drawn from
U([-1, 1]^2). Each step moves it by the action, clipped to ±0.1 per axis; the
reward is the negative Euclidean distance to the goal *after* the move. An
episode lasts 20 steps and never terminates early. The observation is the
position.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from lpdt.envs.base import TaskFamily

N_TASKS = 50
GOAL_SEED = 1337
MAX_STEPS = 20
ACTION_LIMIT = 0.1


def point_robot_goals(n_tasks: int = N_TASKS, seed: int = GOAL_SEED) -> np.ndarray:
    """Goals of the family, ``[n_tasks, 2]``, from a fixed seed (the same on every machine)."""
    rng = np.random.default_rng(seed)
    return rng.uniform(-1.0, 1.0, size=(n_tasks, 2))


class PointRobotEnv(gym.Env):
    """One point-robot task. ``task_id`` picks the goal; ``goal`` overrides it."""

    metadata = {"render_modes": []}

    def __init__(self, task_id: int = 0, goal: list[float] | None = None) -> None:
        super().__init__()
        goals = point_robot_goals()
        if goal is None:
            if not 0 <= int(task_id) < len(goals):
                raise ValueError(f"point_robot task_id must be in 0..{len(goals) - 1}, got {task_id}")
            goal = goals[int(task_id)]
        self.task_id = int(task_id)
        self.goal = np.asarray(goal, dtype=np.float64)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-ACTION_LIMIT, ACTION_LIMIT, shape=(2,), dtype=np.float32)
        self._pos = np.zeros(2, dtype=np.float64)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self._pos = np.zeros(2, dtype=np.float64)
        return self._pos.astype(np.float32), {"goal": self.goal.copy()}

    def step(self, action):
        a = np.clip(np.asarray(action, dtype=np.float64), -ACTION_LIMIT, ACTION_LIMIT)
        self._pos = self._pos + a
        dist = float(np.linalg.norm(self._pos - self.goal))
        return self._pos.astype(np.float32), -dist, False, False, {"goal": self.goal.copy(), "distance": dist}


class PointRobotFamily(TaskFamily):
    """50 goals, train 0–44, test 45–49, 20 steps, rtg scale 10, eval target 0."""

    name = "point_robot"
    env_id = "lpdt/PointRobot-v0"
    obs_dim = 2
    act_dim = 2
    max_episode_steps = MAX_STEPS
    rtg_scale = 10.0
    eval_target = 0.0
    train_tasks = list(range(45))
    test_tasks = list(range(45, 50))
    sac_steps = 2000
    n_tasks = N_TASKS
    param_name, param_size = "goal", 2

    def __init__(self) -> None:
        self._goals = point_robot_goals()

    def seeded_task_params(self, task_id: int) -> dict[str, Any]:
        """``{"goal": [x, y]}`` from :func:`point_robot_goals`."""
        return {"goal": [float(x) for x in self._goals[int(task_id)]]}
