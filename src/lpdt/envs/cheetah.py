"""HalfCheetah task families: ``cheetah_vel`` and ``cheetah_dir`` (Meta-DT's protocol; docs/design.md, §5).

The simulator is Gymnasium's ``HalfCheetah-v5`` (MuJoCo); we replace its
observation and reward.

Observation, 20 float64 values, in this order::

    obs[0:8]   = qpos[1:9]   rootz, rooty, bthigh, bshin, bfoot, fthigh, fshin, ffoot
    obs[8:17]  = qvel[0:9]   rootx, rootz, rooty, bthigh, bshin, bfoot, fthigh, fshin, ffoot
    obs[17:20] = torso xyz   ``data.xpos`` of body ``torso``, world frame, after the step

(``qpos[0]``, the forward position, is left out of the joint part but is the
first torso coordinate.) The forward velocity ``v`` is the finite difference
of the torso's x over one env step, ``(x_after - x_before) / dt`` with
``dt = 5 * 0.01 s``, as in Gymnasium. Rewards, with ``a`` the action as given::

    cheetah_vel:  -|v - v*| - 0.05 * ||a||^2     v* ~ U(0, 3), 50 tasks, train 0-44, test 45-49
    cheetah_dir:   d * v    - 0.05 * ||a||^2     d = +1 (task 0), -1 (task 1), both train and test

Episodes last 200 steps and never terminate early.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium import utils
from gymnasium.envs.mujoco.half_cheetah_v5 import HalfCheetahEnv
from gymnasium.spaces import Box

from lpdt.envs.base import TaskFamily

N_VEL_TASKS = 50
VELOCITY_SEED = 2024
VELOCITY_RANGE = (0.0, 3.0)
DIRECTIONS = (1.0, -1.0)
CTRL_COST = 0.05
MAX_STEPS = 200
OBS_DIM = 20


def velocity_error(observations: np.ndarray, last_observation: np.ndarray, target: float,
                   dt: float = 0.05) -> float:
    """Mean |v − v*| over an episode, from its observations alone (torso x at obs[17], after each step).

    ``observations [T, 20]`` are the states the actions were taken in and ``last_observation``
    the state after the last action, so ``v_t = (x_{t+1} − x_t) / dt`` is each step's velocity,
    exactly as the reward saw it (the first state's torso x is the one after reset).
    """
    x = np.concatenate([np.asarray(observations)[:, 17], [np.asarray(last_observation)[17]]])
    return float(np.mean(np.abs(np.diff(x) / dt - float(target))))


def cheetah_velocities(n_tasks: int = N_VEL_TASKS, seed: int = VELOCITY_SEED) -> np.ndarray:
    """Target velocities of ``cheetah_vel``, ``[n_tasks]``, from a fixed seed."""
    rng = np.random.default_rng(seed)
    return rng.uniform(*VELOCITY_RANGE, size=n_tasks)


class _CheetahTaskEnv(HalfCheetahEnv):
    """HalfCheetah-v5 with our 20-dim observation; subclasses define the task reward."""

    def __init__(self, render_mode: str | None = None, **mujoco_kwargs: Any) -> None:
        super().__init__(render_mode=render_mode, **mujoco_kwargs)
        self._torso = self.model.body("torso").id
        self.observation_space = Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float64)

    def _get_obs(self) -> np.ndarray:
        qpos, qvel = self.data.qpos, self.data.qvel
        return np.concatenate([qpos[1:], qvel, self.data.xpos[self._torso]]).astype(np.float64)

    def _task_reward(self, velocity: float, action: np.ndarray) -> tuple[float, dict[str, float]]:
        raise NotImplementedError

    def _task_info(self) -> dict[str, Any]:
        raise NotImplementedError

    def _get_reset_info(self) -> dict[str, Any]:
        return {"x_position": float(self.data.qpos[0]), **self._task_info()}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One env step (5 MuJoCo steps); never terminates, the time limit truncates."""
        action = np.asarray(action, dtype=np.float64)
        x_before = float(self.data.qpos[0])
        self.do_simulation(action, self.frame_skip)
        # mj_step leaves body poses one substep behind qpos; refresh them for the observation
        mujoco.mj_kinematics(self.model, self.data)
        x_after = float(self.data.qpos[0])
        velocity = (x_after - x_before) / self.dt
        reward, terms = self._task_reward(velocity, action)
        info = {"x_position": x_after, "x_velocity": velocity, **terms, **self._task_info()}
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), reward, False, False, info


class CheetahVelEnv(_CheetahTaskEnv):
    """Run at a target velocity. ``task_id`` picks it; ``velocity`` overrides it."""

    def __init__(
        self,
        task_id: int = 0,
        velocity: float | None = None,
        render_mode: str | None = None,
        **mujoco_kwargs: Any,
    ) -> None:
        if velocity is None:
            velocities = cheetah_velocities()
            if not 0 <= int(task_id) < len(velocities):
                raise ValueError(f"cheetah_vel task_id must be in 0..{len(velocities) - 1}, got {task_id}")
            velocity = float(velocities[int(task_id)])
        super().__init__(render_mode=render_mode, **mujoco_kwargs)
        utils.EzPickle.__init__(self, task_id, velocity, render_mode, **mujoco_kwargs)
        self.task_id = int(task_id)
        self.target_velocity = float(velocity)

    def _task_reward(self, velocity: float, action: np.ndarray) -> tuple[float, dict[str, float]]:
        run = -abs(velocity - self.target_velocity)
        ctrl = CTRL_COST * float(np.sum(np.square(action)))
        return run - ctrl, {"reward_run": run, "reward_ctrl": -ctrl}

    def _task_info(self) -> dict[str, Any]:
        return {"target_velocity": self.target_velocity}


class CheetahDirEnv(_CheetahTaskEnv):
    """Run forward (task 0) or backward (task 1). ``direction`` (±1) overrides ``task_id``."""

    def __init__(
        self,
        task_id: int = 0,
        direction: float | None = None,
        render_mode: str | None = None,
        **mujoco_kwargs: Any,
    ) -> None:
        if direction is None:
            if not 0 <= int(task_id) < len(DIRECTIONS):
                raise ValueError(f"cheetah_dir task_id must be 0 or 1, got {task_id}")
            direction = DIRECTIONS[int(task_id)]
        super().__init__(render_mode=render_mode, **mujoco_kwargs)
        utils.EzPickle.__init__(self, task_id, direction, render_mode, **mujoco_kwargs)
        self.task_id = int(task_id)
        self.direction = float(direction)

    def _task_reward(self, velocity: float, action: np.ndarray) -> tuple[float, dict[str, float]]:
        run = self.direction * velocity
        ctrl = CTRL_COST * float(np.sum(np.square(action)))
        return run - ctrl, {"reward_run": run, "reward_ctrl": -ctrl}

    def _task_info(self) -> dict[str, Any]:
        return {"direction": self.direction}


class CheetahVelFamily(TaskFamily):
    """50 target velocities ~ U(0, 3), train 0-44, test 45-49, 200 steps, rtg scale 500, target 0."""

    name = "cheetah_vel"
    env_id = "lpdt/CheetahVel-v0"
    obs_dim = OBS_DIM
    act_dim = 6
    max_episode_steps = MAX_STEPS
    rtg_scale = 500.0
    eval_target = 0.0
    train_tasks = list(range(45))
    test_tasks = list(range(45, 50))
    sac_steps = 500_000
    n_tasks = N_VEL_TASKS
    param_name, param_size = "velocity", 0

    def __init__(self) -> None:
        self._velocities = cheetah_velocities()

    def seeded_task_params(self, task_id: int) -> dict[str, Any]:
        """``{"velocity": v*}``."""
        return {"velocity": float(self._velocities[int(task_id)])}


class CheetahDirFamily(TaskFamily):
    """Directions +1 / -1 (tasks 0 / 1, both train and test), 200 steps, rtg scale 500, target 1500."""

    name = "cheetah_dir"
    env_id = "lpdt/CheetahDir-v0"
    obs_dim = OBS_DIM
    act_dim = 6
    max_episode_steps = MAX_STEPS
    rtg_scale = 500.0
    eval_target = 1500.0
    train_tasks = [0, 1]
    test_tasks = [0, 1]
    sac_steps = 500_000
    n_tasks = len(DIRECTIONS)
    param_name, param_size = "direction", 0

    def seeded_task_params(self, task_id: int) -> dict[str, Any]:
        """``{"direction": ±1.0}``."""
        return {"direction": float(DIRECTIONS[int(task_id)])}
