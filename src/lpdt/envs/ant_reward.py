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
