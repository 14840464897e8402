"""The task-family contract (DESIGN §2).

A :class:`TaskFamily` describes a distribution of tasks that share dynamics
and spaces but differ in one parameter (a goal, a velocity, a direction ...).
Task parameters are generated from a fixed seed so that every run and every
dataset sees the same tasks; they are also stored in dataset manifests.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

import gymnasium as gym
import numpy as np


class TaskFamily(ABC):
    """A family of related tasks: the unit that datasets, training and evaluation share."""

    #: registry name, e.g. ``"point_robot"``
    name: str
    #: registered Gymnasium id; ``gym.make(env_id, task_id=i)`` rebuilds task ``i``
    env_id: str
    obs_dim: int
    act_dim: int
    max_episode_steps: int
    #: returns-to-go are divided by this before they enter the model
    rtg_scale: float
    #: return-to-go that conditions the first evaluation step
    eval_target: float
    train_tasks: list[int]
    test_tasks: list[int]
    #: default SAC steps per task used by the paper's protocol
    sac_steps: int = 2000

    @abstractmethod
    def task_params(self, task_id: int) -> dict[str, Any]:
        """JSON-serialisable parameters of one task (goal, velocity, ...)."""

    def make_env(self, task_id: int, **kwargs: Any) -> gym.Env:
        """A fresh Gymnasium env of task ``task_id`` with the time limit applied."""
        self.check_task(task_id)
        return gym.make(self.env_id, task_id=task_id, **kwargs)

    @property
    def all_tasks(self) -> list[int]:
        """Every task id of the family (train and test, without duplicates, sorted)."""
        return sorted(set(self.train_tasks) | set(self.test_tasks))

    def check_task(self, task_id: int) -> None:
        """Raise a clear ``ValueError`` for a task id outside the family."""
        if int(task_id) not in self.all_tasks:
            raise ValueError(
                f"task {task_id} is not in family {self.name!r}; "
                f"valid ids are {self.all_tasks[0]}..{self.all_tasks[-1]}"
            )

    def action_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Low and high bounds of the action space (float32 arrays)."""
        env = self.make_env(self.all_tasks[0])
        try:
            space = env.action_space
            return space.low.astype(np.float32), space.high.astype(np.float32)
        finally:
            env.close()

    def describe(self) -> dict[str, Any]:
        """Everything a manifest records about the family."""
        return {
            "name": self.name,
            "env_id": self.env_id,
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "max_episode_steps": self.max_episode_steps,
            "rtg_scale": self.rtg_scale,
            "eval_target": self.eval_target,
            "train_tasks": list(self.train_tasks),
            "test_tasks": list(self.test_tasks),
            "task_params": {str(t): self.task_params(t) for t in self.all_tasks},
        }
