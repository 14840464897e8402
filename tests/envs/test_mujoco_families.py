"""MuJoCo task families: cheetah_vel, cheetah_dir, ant_dir (docs/design.md, §5)."""

from __future__ import annotations

import json
import pickle
import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("mujoco")
pytest.importorskip("gymnasium.envs.mujoco.half_cheetah_v5")

from gymnasium.utils.env_checker import check_env  # noqa: E402

from lpdt.envs import get_family  # noqa: E402
from lpdt.envs.ant import AntDirFamily  # noqa: E402
from lpdt.envs.cheetah import CheetahDirFamily, CheetahVelFamily  # noqa: E402

# name: (obs_dim, act_dim, steps, train ids, test ids, rtg scale, eval target, env id)
PROTOCOL = {
    "cheetah_vel": (20, 6, 200, list(range(45)), list(range(45, 50)), 500.0, 0.0, "lpdt/CheetahVel-v0"),
    "cheetah_dir": (20, 6, 200, [0, 1], [0, 1], 500.0, 1500.0, "lpdt/CheetahDir-v0"),
    "ant_dir": (27, 8, 200, list(range(45)), list(range(45, 50)), 500.0, 1500.0, "lpdt/AntDir-v0"),
}
DT = 0.05  # 5 MuJoCo steps of 0.01 s


@pytest.mark.parametrize("name", sorted(PROTOCOL))
def test_protocol_dims_and_splits(name: str) -> None:
    obs_dim, act_dim, steps, train, test, scale, target, env_id = PROTOCOL[name]
    fam = get_family(name)
    assert (fam.name, fam.obs_dim, fam.act_dim, fam.max_episode_steps) == (name, obs_dim, act_dim, steps)
    assert (fam.train_tasks, fam.test_tasks) == (train, test)
    assert (fam.rtg_scale, fam.eval_target, fam.env_id, fam.sac_steps) == (scale, target, env_id, 500_000)
    env = fam.make_env(test[-1])
    try:
        assert env.spec.id == env_id and env.spec.max_episode_steps == steps
        assert env.observation_space.shape == (obs_dim,) and env.action_space.shape == (act_dim,)
        assert env.unwrapped.dt == pytest.approx(DT)
        obs, _ = env.reset(seed=0)
        assert obs.shape == (obs_dim,) and env.observation_space.contains(obs)
    finally:
        env.close()
    json.dumps(fam.describe())
    with pytest.raises(ValueError):
        fam.make_env(max(fam.all_tasks) + 1)


@pytest.mark.parametrize("name", sorted(PROTOCOL))
def test_env_checker(name: str) -> None:
    fam = get_family(name)
    env = fam.make_env(fam.test_tasks[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # infinite Box bounds, as in Gymnasium's own MuJoCo envs
        # no display here: "human" rendering would abort the process
        check_env(env.unwrapped, skip_render_check=True)
    env.close()


def _torso(env: gym.Env) -> np.ndarray:
    u = env.unwrapped
    return u.data.xpos[u.model.body("torso").id].copy()


@pytest.mark.parametrize(("name", "task"), [("cheetah_vel", 3), ("cheetah_vel", 47), ("cheetah_dir", 0),
                                            ("cheetah_dir", 1)])
def test_cheetah_reward_and_obs_from_state(name: str, task: int) -> None:
    fam = get_family(name)
    params = fam.task_params(task)
    env = fam.make_env(task)
    u = env.unwrapped
    obs, _ = env.reset(seed=task)
    rng = np.random.default_rng(task)
    for _ in range(8):
        np.testing.assert_array_equal(obs[:8], u.data.qpos[1:])
        np.testing.assert_array_equal(obs[8:17], u.data.qvel)
        np.testing.assert_array_equal(obs[17:20], _torso(env))
        torso_before = _torso(env)
        a = rng.uniform(-1.0, 1.0, size=6).astype(np.float32)
        obs, reward, terminated, truncated, info = env.step(a)
        torso_after = _torso(env)
        assert torso_after[0] == pytest.approx(u.data.qpos[0], abs=1e-12)  # body poses are fresh
        v = (torso_after[0] - torso_before[0]) / DT
        ctrl = 0.05 * float(np.sum(np.square(a.astype(np.float64))))
        if name == "cheetah_vel":
            expected = -abs(v - params["velocity"]) - ctrl
        else:
            expected = params["direction"] * v - ctrl
        assert reward == pytest.approx(expected, abs=1e-6)
        assert not terminated and not truncated
        assert info["x_velocity"] == pytest.approx(v, abs=1e-6)
    env.close()


@pytest.mark.parametrize("task", [0, 46])
def test_ant_reward_and_obs_from_state(task: int) -> None:
    fam = get_family("ant_dir")
    theta = fam.task_params(task)["angle"]
    env = fam.make_env(task)
    u = env.unwrapped
    obs, _ = env.reset(seed=task)
    rng = np.random.default_rng(task)
    for _ in range(8):
        np.testing.assert_array_equal(obs[:13], u.data.qpos[2:])
        np.testing.assert_array_equal(obs[13:27], u.data.qvel)
        torso_before = _torso(env)
        a = rng.uniform(-1.0, 1.0, size=8).astype(np.float32)
        obs, reward, terminated, truncated, _ = env.step(a)
        torso_after = _torso(env)
        np.testing.assert_allclose(torso_after, u.data.qpos[:3], atol=1e-12)
        v_xy = (torso_after[:2] - torso_before[:2]) / DT
        ctrl = 0.5 * np.sum(np.square(a.astype(np.float64)))
        expected = v_xy @ np.array([np.cos(theta), np.sin(theta)]) - ctrl + 1.0
        assert reward == pytest.approx(float(expected), abs=1e-6)
        assert not terminated and not truncated
    env.close()


def test_ant_never_terminates_early() -> None:
    env = get_family("ant_dir").make_env(5)
    env.reset(seed=0)
    env.action_space.seed(0)
    for t in range(1, 201):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        assert not terminated
        assert truncated == (t == 200)
    env.close()


def test_task_params_fixed_and_in_range() -> None:
    a, b = CheetahVelFamily(), CheetahVelFamily()
    vels = [a.task_params(t)["velocity"] for t in a.all_tasks]
    assert vels == [b.task_params(t)["velocity"] for t in b.all_tasks]
    assert len(vels) == 50 and len(set(vels)) == 50 and all(0.0 <= v <= 3.0 for v in vels)
    assert all(type(v) is float for v in vels)

    a, b = AntDirFamily(), AntDirFamily()
    angles = [a.task_params(t)["angle"] for t in a.all_tasks]
    assert angles == [b.task_params(t)["angle"] for t in b.all_tasks]
    assert len(set(angles)) == 50 and all(0.0 <= x < 2 * np.pi for x in angles)

    d = CheetahDirFamily()
    assert [d.task_params(t) for t in (0, 1)] == [{"direction": 1.0}, {"direction": -1.0}]
    with pytest.raises(ValueError):
        d.task_params(2)


def test_env_matches_task_params_and_overrides() -> None:
    fam = get_family("cheetah_vel")
    env = fam.make_env(12)
    assert env.unwrapped.target_velocity == fam.task_params(12)["velocity"]
    clone = pickle.loads(pickle.dumps(env.unwrapped))  # EzPickle rebuilds the same task
    assert clone.target_velocity == env.unwrapped.target_velocity
    env.close()
    clone.close()
    env = gym.make("lpdt/CheetahVel-v0", velocity=1.25)
    assert env.unwrapped.target_velocity == 1.25
    env.close()
    env = gym.make("lpdt/AntDir-v0", task_id=7)
    assert env.unwrapped.angle == get_family("ant_dir").task_params(7)["angle"]
    env.close()


def test_importing_registry_is_lazy() -> None:
    code = "import sys, lpdt.envs; assert not {'mujoco', 'metaworld'} & set(sys.modules), sys.modules.keys()"
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


def test_velocity_error_from_observations_matches_the_reward() -> None:
    from lpdt.envs.cheetah import velocity_error

    fam = get_family("cheetah_vel")
    env = fam.make_env(3)
    target = fam.task_params(3)["velocity"]
    obs, _ = env.reset(seed=0)
    rng = np.random.default_rng(0)
    states, runs = [obs], []
    for _ in range(30):
        obs, _, _, _, info = env.step(rng.uniform(-1, 1, 6))
        states.append(obs)
        runs.append(info["reward_run"])  # -|v - v*| as the reward computed it
    env.close()
    got = velocity_error(np.array(states[:-1]), states[-1], target)
    assert got == pytest.approx(-np.mean(runs), rel=1e-6)
    assert velocity_error(np.array(states[:-1]), states[-1], target + 10) > got + 5


def test_ant_goal_velocity_from_rewards_and_actions_matches_the_env() -> None:
    """goal_velocity inverts the reward: it equals the env's own v_xy · (cos θ, sin θ) at every step."""
    from lpdt.envs.ant import goal_velocity

    fam = get_family("ant_dir")
    env = fam.make_env(46)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    rews, acts, fwd = [], [], []
    theta = fam.task_params(46)["angle"]
    for _ in range(25):
        a = rng.uniform(-1, 1, 8)
        _, r, _, _, info = env.step(a)
        rews.append(r)
        acts.append(a)
        fwd.append(info["x_velocity"] * np.cos(theta) + info["y_velocity"] * np.sin(theta))
    env.close()
    got = goal_velocity(np.array(rews, np.float32), np.array(acts, np.float32))
    assert got.shape == (25,) and np.allclose(got, fwd, atol=1e-4)
    assert not np.allclose(got, np.array(rews) - 1.0, atol=1e-3)  # the control cost is added back


def _quat_mul(p: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Hamilton product of two (w, x, y, z) quaternions, written out (independent of goal_frame_matrix)."""
    a1, b1, c1, d1 = p
    a2, b2, c2, d2 = q
    return np.array([a1 * a2 - b1 * b2 - c1 * c2 - d1 * d2, a1 * b2 + b1 * a2 + c1 * d2 - d1 * c2,
                     a1 * c2 - b1 * d2 + c1 * a2 + d1 * b2, a1 * d2 + b1 * c2 - c1 * b2 + d1 * a2])


def test_ant_goal_frame_puts_the_goal_along_x() -> None:
    """obs @ A(θ): a torso heading θ has the identity orientation, a velocity along the goal is (|v|, 0), and the
    map is a rotation (orthogonal), so nothing of the observation is lost."""
    from lpdt.envs.ant_reward import goal_frame_matrix

    fam = get_family("ant_dir")
    for t in (0, 17, 46):
        theta = fam.task_params(t)["angle"]
        a = fam.sac_obs_map(t)
        np.testing.assert_array_equal(a, goal_frame_matrix(theta))
        np.testing.assert_allclose(a @ a.T, np.eye(27), atol=1e-12)
        obs = np.random.default_rng(t).normal(size=27)
        obs[1:5] = [np.cos(theta / 2), 0.0, 0.0, np.sin(theta / 2)]  # heading θ
        obs[13:15] = 2.5 * np.array([np.cos(theta), np.sin(theta)])  # 2.5 m/s along the goal
        out = obs @ a
        np.testing.assert_allclose(out[1:5], [1.0, 0.0, 0.0, 0.0], atol=1e-12)
        np.testing.assert_allclose(out[13:15], [2.5, 0.0], atol=1e-12)
        keep = np.r_[0, 5:13, 15:27]
        np.testing.assert_array_equal(out[keep], obs[keep])
    assert get_family("cheetah_vel").sac_obs_map(0) is None  # the default: no frame


def test_ant_goal_frame_is_a_symmetry_of_the_dynamics() -> None:
    """The same ant turned by φ about the vertical and driven by the same actions: its observations, seen in the
    frame turned by φ, are the unturned ant's, step after step (MuJoCo: a free joint's linear velocity is in the
    world frame, its angular velocity in the body's, as the map assumes)."""
    from lpdt.envs.ant_reward import goal_frame_matrix

    fam = get_family("ant_dir")
    phi = 1.1
    e0, e1 = fam.make_env(3).unwrapped, fam.make_env(3).unwrapped
    e0.reset(seed=3)
    e1.reset(seed=3)
    qpos, qvel = e0.data.qpos.copy(), e0.data.qvel.copy()
    rot = np.array([[np.cos(phi), -np.sin(phi)], [np.sin(phi), np.cos(phi)]])
    qpos[0:2], qvel[0:2] = rot @ qpos[0:2], rot @ qvel[0:2]
    qpos[3:7] = _quat_mul(np.array([np.cos(phi / 2), 0.0, 0.0, np.sin(phi / 2)]), qpos[3:7])
    e1.set_state(qpos, qvel)
    a_phi = goal_frame_matrix(phi)
    rng = np.random.default_rng(0)
    for _ in range(30):
        act = rng.uniform(-1.0, 1.0, size=8)
        o0, *_ = e0.step(act)
        o1, *_ = e1.step(act)
        assert np.abs(o1 - o0).max() > 0.1  # the raw observations differ ...
        np.testing.assert_allclose(o1 @ a_phi, o0, atol=1e-8)  # ... the turned frame's are the same
    e0.close()
    e1.close()
