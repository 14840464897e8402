"""The task-family contract (docs/design.md, §5).

A :class:`TaskFamily` describes a distribution of tasks that share dynamics
and spaces but differ in one parameter (a goal, a velocity, a direction ...).
Task parameters are generated from a fixed seed so that every run and every
dataset sees the same tasks, or read from a file (:meth:`TaskFamily.with_tasks_file`,
config ``family_tasks``: Meta-DT's task files); they are stored in dataset manifests
and passed to every env as keyword arguments, so a recovered env is the same task.
"""

from __future__ import annotations

import copy
from abc import ABC
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from lpdt.errors import ConfigError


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
    #: name of the one task parameter (the key of :meth:`task_params`), e.g. ``"goal"``
    param_name: str = ""
    #: numbers in that parameter: 0 for a scalar, k for a list of k numbers
    param_size: int = 0
    #: Meta-DT's name for the parameter in its ``task_goals.pkl`` (default: ``param_name``)
    metadt_key: str = ""
    #: absolute path of the task-parameter file, "" for the seeded tasks
    tasks_file: str = ""
    #: sha256 of that file
    tasks_sha256: str = ""
    _file_params: dict[int, dict[str, Any]] | None = None

    @property
    def n_tasks(self) -> int:
        """How many task ids the family defines (ids ``0 .. n_tasks - 1``; families set it)."""
        return max(self.all_tasks) + 1

    def seeded_task_params(self, task_id: int) -> dict[str, Any]:
        """The family's own parameters of one task (from its fixed seed); families override this."""
        raise NotImplementedError(f"family {self.name!r} defines neither task_params nor seeded_task_params")

    def task_params(self, task_id: int) -> dict[str, Any]:
        """JSON-serialisable parameters of one task (goal, velocity, ...): the file's, else the seeded ones."""
        self.check_task(task_id)
        if self._file_params is not None:
            return copy.deepcopy(self._file_params[int(task_id)])
        return self.seeded_task_params(task_id)

    def sac_task_vector(self, task_id: int) -> np.ndarray:
        """The task as the task-conditioned SAC of ``collect.backend=multitask`` sees it: the values of
        :meth:`task_params`, keys sorted, flattened (a velocity, a direction, a goal). A family whose raw
        parameter is a poor input overrides it (Ant-dir: the goal's unit vector, not its angle). Raises
        ``TypeError``/``ValueError`` for parameters that are not numbers."""
        params = self.task_params(task_id)
        return np.concatenate([np.ravel(np.asarray(params[k], np.float32)) for k in sorted(params)])

    def sac_obs_map(self, task_id: int) -> np.ndarray | None:
        """``A [obs_dim, obs_dim]`` such that ``obs @ A`` is the observation in the task's own frame, or None
        (the default: the family has none). ``collect.task_frame`` makes the multitask SAC see every task's
        observations that way; a family whose tasks are one task seen from different frames defines it
        (Ant-dir: the world turned so that the goal direction is +x)."""
        return None

    def env_kwargs(self, task_id: int) -> dict[str, Any]:
        """Keyword arguments that fix the task in the env (its parameters; stored in the env's spec)."""
        return self.task_params(task_id)

    def make_env(self, task_id: int, **kwargs: Any) -> gym.Env:
        """A fresh Gymnasium env of task ``task_id`` with the time limit applied and the task's parameters."""
        self.check_task(task_id)
        return gym.make(self.env_id, task_id=task_id, **{**self.env_kwargs(task_id), **kwargs})

    def with_tasks_file(self, path: str | Path) -> TaskFamily:
        """A copy of the family whose task parameters come from ``path`` (see :mod:`lpdt.envs.tasks_file`).

        The file needs one entry per task id (``n_tasks``), else :class:`lpdt.errors.ConfigError`.
        """
        from lpdt.envs.tasks_file import read_tasks_file
        from lpdt.utils import sha256_file

        if not self.param_name:
            raise ConfigError(f"family {self.name!r} cannot read its tasks from a file (family_tasks); "
                              "leave family_tasks empty")
        params = read_tasks_file(path, self)
        fam = copy.copy(self)
        fam._file_params = dict(enumerate(params))
        fam.tasks_file = str(Path(path).absolute())
        fam.tasks_sha256 = sha256_file(path)
        return fam

    def tasks_source(self) -> dict[str, str] | None:
        """``{"path", "sha256"}`` of the task-parameter file, or None for the seeded tasks."""
        if self._file_params is None:
            return None
        return {"path": self.tasks_file, "sha256": self.tasks_sha256}

    @property
    def all_tasks(self) -> list[int]:
        """Every task id of the family (train and test, without duplicates, sorted)."""
        return sorted(set(self.train_tasks) | set(self.test_tasks))

    def holdout_tasks(self, n: int) -> list[int]:
        """The ``n`` training tasks that ``train.holdout=n`` keeps out of training for model selection: evenly
        spaced through :attr:`train_tasks` (the middle of each of ``n`` equal stretches), so they spread over the
        family's task parameters as the test tasks do. ``n=0``: none.

        Raises ConfigError where the family cannot spare them: its training tasks are also its test tasks
        (Cheetah-dir's two: select on evaluation seeds there), or fewer than 2 training tasks would remain.
        """
        n = int(n)
        if n <= 0:
            return []
        train = list(self.train_tasks)
        shared = sorted(set(train) & set(self.test_tasks))
        if shared:
            raise ConfigError(f"train.holdout={n}: family {self.name!r}'s training tasks {shared} are also its test "
                              "tasks, so holding some out would train on fewer tasks than the reported runs see; "
                              "select on evaluation seeds disjoint from the reported ones instead (lpdt tune "
                              "does so for this family)")
        if len(train) - n < 2:
            raise ConfigError(f"train.holdout={n}: family {self.name!r} has {len(train)} training tasks, and at least "
                              f"2 must remain to train on; hold out at most {max(len(train) - 2, 0)}")
        return [train[int((i + 0.5) * len(train) / n)] for i in range(n)]

    def training_tasks(self, holdout: int = 0) -> list[int]:
        """The tasks a run trains on: :attr:`train_tasks` less the ``holdout`` held out (:meth:`holdout_tasks`)."""
        held = set(self.holdout_tasks(holdout))
        return [t for t in self.train_tasks if t not in held]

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
            "tasks_file": self.tasks_source(),
        }
