"""Ant-dir's task constants and reward arithmetic, without MuJoCo (``lpdt data info`` reads datasets with them
where the simulator is not installed). The env itself is :mod:`lpdt.envs.ant`::

    reward = v_xy · (cos θ, sin θ) - CTRL_COST * ||a||^2 + SURVIVE_REWARD
"""

from __future__ import annotations

import numpy as np

N_TASKS = 50
ANGLE_SEED = 4242
CTRL_COST = 0.5
SURVIVE_REWARD = 1.0
MAX_STEPS = 200
OBS_DIM = 27


def ant_angles(n_tasks: int = N_TASKS, seed: int = ANGLE_SEED) -> np.ndarray:
    """Goal directions of ``ant_dir`` in radians, ``[n_tasks]``, from a fixed seed."""
    rng = np.random.default_rng(seed)
    return rng.uniform(0.0, 2.0 * np.pi, size=n_tasks)


def goal_velocity(rewards: np.ndarray, actions: np.ndarray) -> np.ndarray:
    """The torso's planar velocity along the goal direction at each step, ``v_xy · (cos θ, sin θ)``, [T],
    recovered from the stored rewards [T] and actions [T, 8] by inverting the reward above (``lpdt data info``
    shows its episode mean per task, as it shows |v − v*| for Cheetah-vel). Exact for data this env rewarded;
    for imported data rewarded by another Ant env (with a contact cost) an approximation."""
    r = np.asarray(rewards, np.float64).reshape(-1)
    a = np.asarray(actions, np.float64).reshape(r.shape[0], -1)
    return r - SURVIVE_REWARD + CTRL_COST * np.sum(np.square(a), axis=1)


def goal_frame_matrix(theta: float) -> np.ndarray:
    """``A [27, 27]`` with ``obs @ A`` the observation seen from the goal's frame: the world turned about the
    vertical axis by ``-θ``, so that the goal direction becomes +x.

    Only two parts of the observation depend on the world's heading, and both turn linearly:

    - the torso quaternion ``q = obs[1:5]`` (w, x, y, z) becomes ``p ⊗ q`` with ``p = (cos θ/2, 0, 0, -sin θ/2)``
      (the Hamilton product with a fixed ``p`` is linear in ``q``);
    - the torso's world-frame planar velocity ``obs[13:15]`` becomes ``R(-θ) v``.

    Heights, joint angles and velocities, the vertical velocity and the angular velocity (a free joint's
    angular velocity is in the body's own frame) stay. Flat ground and vertical gravity make the dynamics
    the same in every heading, and the reward is the same in both frames (``v_xy · (cos θ, sin θ)`` is the
    goal-frame x velocity), so in the goal's frame all 50 tasks are one task, "run along +x", up to the
    ant's starting heading: the collection's multitask SAC can use that (``collect.task_frame``).
    """
    c, s = float(np.cos(theta)), float(np.sin(theta))
    ch, sh = float(np.cos(theta / 2.0)), float(-np.sin(theta / 2.0))  # p = (ch, 0, 0, sh)
    a = np.eye(OBS_DIM)
    # p ⊗ q, q = (w, x, y, z) at obs[1:5]; column j of A is the new obs[j] as a combination of the old
    q = slice(1, 5)
    a[q, q] = np.array([[ch, 0.0, 0.0, sh],     # w' = ch w - sh z ; rows: old w, x, y, z
                        [0.0, ch, sh, 0.0],     # x' = ch x - sh y
                        [0.0, -sh, ch, 0.0],    # y' = ch y + sh x
                        [-sh, 0.0, 0.0, ch]])   # z' = ch z + sh w
    v = slice(13, 15)
    a[v, v] = np.array([[c, -s],                # vx' =  c vx + s vy ; rows: old vx, vy
                        [s, c]])                # vy' = -s vx + c vy
    return a
