"""Ant direction family ``ant_dir`` (Meta-DT's protocol; docs/design.md, §5).

The simulator is Gymnasium's ``Ant-v5`` (MuJoCo) with the healthy check off
(no early termination), no contact forces in the observation and contact cost
0; we compute our own observation and reward.

Observation, 27 float64 values, in this order::

    obs[0:13]  = qpos[2:15]   torso z, torso orientation quaternion (w, x, y, z), 8 hip/ankle angles
    obs[13:27] = qvel[0:14]   torso linear velocity (3), torso angular velocity (3), 8 joint velocities

The torso's planar velocity ``v_xy`` is the finite difference of its (x, y)
position over one env step, ``(xy_after - xy_before) / dt`` with
``dt = 5 * 0.01 s``. With goal angle ``θ`` and ``a`` the action as given::

    reward = v_xy · (cos θ, sin θ) - 0.5 * ||a||^2 + 1

50 angles θ ~ U(0, 2π) from a fixed seed; train 0-44, test 45-49; 200 steps.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium import utils
from gymnasium.envs.mujoco.ant_v5 import AntEnv
from gymnasium.spaces import Box

from lpdt.envs.ant_reward import (  # noqa: F401 - the task's constants, re-exported here
    ANGLE_SEED,
    CTRL_COST,
    MAX_STEPS,
    N_TASKS,
    OBS_DIM,
    SURVIVE_REWARD,
    ant_angles,
    goal_frame_matrix,
    goal_velocity,
)
from lpdt.envs.base import TaskFamily


class AntDirEnv(AntEnv):
    """Move the ant's torso along a goal direction. ``task_id`` picks it; ``angle`` overrides it."""

    def __init__(
        self,
        task_id: int = 0,
        angle: float | None = None,
        render_mode: str | None = None,
        **mujoco_kwargs: Any,
    ) -> None:
        if angle is None:
            angles = ant_angles()
            if not 0 <= int(task_id) < len(angles):
                raise ValueError(f"ant_dir task_id must be in 0..{len(angles) - 1}, got {task_id}")
            angle = float(angles[int(task_id)])
        super().__init__(
            render_mode=render_mode,
            terminate_when_unhealthy=False,
            contact_cost_weight=0.0,
            include_cfrc_ext_in_observation=False,
            exclude_current_positions_from_observation=True,
            **mujoco_kwargs,
        )
        utils.EzPickle.__init__(self, task_id, angle, render_mode, **mujoco_kwargs)
        self.task_id = int(task_id)
        self.angle = float(angle)
        self._direction = np.array([np.cos(self.angle), np.sin(self.angle)])
        self.observation_space = Box(-np.inf, np.inf, shape=(OBS_DIM,), dtype=np.float64)

    def _get_obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos[2:], self.data.qvel]).astype(np.float64)

    def _get_reset_info(self) -> dict[str, Any]:
        return {"x_position": float(self.data.qpos[0]), "y_position": float(self.data.qpos[1]),
                "angle": self.angle}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """One env step (5 MuJoCo steps); never terminates, the time limit truncates."""
        action = np.asarray(action, dtype=np.float64)
        # the free joint's position is the torso's position in the world frame
        xy_before = self.data.qpos[0:2].copy()
        self.do_simulation(action, self.frame_skip)
        mujoco.mj_kinematics(self.model, self.data)  # keep body poses in step with qpos
        xy_after = self.data.qpos[0:2].copy()
        velocity = (xy_after - xy_before) / self.dt
        forward = float(velocity @ self._direction)
        ctrl = CTRL_COST * float(np.sum(np.square(action)))
        reward = forward - ctrl + SURVIVE_REWARD
        info = {
            "x_position": float(xy_after[0]),
            "y_position": float(xy_after[1]),
            "x_velocity": float(velocity[0]),
            "y_velocity": float(velocity[1]),
            "reward_forward": forward,
            "reward_ctrl": -ctrl,
            "reward_survive": SURVIVE_REWARD,
            "angle": self.angle,
        }
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), reward, False, False, info


class AntDirFamily(TaskFamily):
    """50 goal angles ~ U(0, 2π), train 0-44, test 45-49, 200 steps, rtg scale 500, target 1500."""

    name = "ant_dir"
    env_id = "lpdt/AntDir-v0"
    obs_dim = OBS_DIM
    act_dim = 8
    max_episode_steps = MAX_STEPS
    rtg_scale = 500.0
    eval_target = 1500.0
    train_tasks = list(range(45))
    test_tasks = list(range(45, 50))
    sac_steps = 500_000
    n_tasks = N_TASKS
    param_name, param_size = "angle", 0
    metadt_key = "goal"  # Meta-DT's task_goals.pkl: [{"goal": θ}, ...]

    def __init__(self) -> None:
        self._angles = ant_angles()

    def seeded_task_params(self, task_id: int) -> dict[str, Any]:
        """``{"angle": θ}`` in radians."""
        return {"angle": float(self._angles[int(task_id)])}

    def sac_task_vector(self, task_id: int) -> np.ndarray:
        """``(cos θ, sin θ)``: the goal direction as the multitask SAC's input. The angle itself would put two
        nearly equal directions at θ ≈ 0 and θ ≈ 2π at the two ends of the input's range. (Meta-DT's per-task
        SACs see no task input at all; this only matters for ``collect.backend=multitask``.)"""
        theta = float(self.task_params(task_id)["angle"])
        return np.array([np.cos(theta), np.sin(theta)], np.float32)

    def sac_obs_map(self, task_id: int) -> np.ndarray:
        """The goal's frame (:func:`lpdt.envs.ant_reward.goal_frame_matrix`): ``obs @ A`` sees the goal along +x."""
        return goal_frame_matrix(float(self.task_params(task_id)["angle"]))
