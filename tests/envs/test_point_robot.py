import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from lpdt.envs import get_family, list_families
from lpdt.envs.point_robot import point_robot_goals


def test_family_protocol():
    fam = get_family("point_robot")
    assert (fam.obs_dim, fam.act_dim, fam.max_episode_steps) == (2, 2, 20)
    assert fam.train_tasks == list(range(45)) and fam.test_tasks == list(range(45, 50))
    assert not set(fam.train_tasks) & set(fam.test_tasks)
    assert (fam.rtg_scale, fam.eval_target) == (10.0, 0.0)
    assert "point_robot" in list_families()


def test_goals_fixed_seed_in_range_and_distinct():
    g = point_robot_goals()
    assert g.shape == (50, 2) and (np.abs(g) <= 1).all()
    np.testing.assert_array_equal(g, point_robot_goals())
    assert len({tuple(x) for x in g}) == 50
    fam = get_family("point_robot")
    assert fam.task_params(7) == {"goal": [float(g[7, 0]), float(g[7, 1])]}
    with pytest.raises(ValueError, match="task 50"):
        fam.task_params(50)


def test_dynamics_and_reward_by_hand():
    fam = get_family("point_robot")
    env = fam.make_env(3)
    goal = np.array(fam.task_params(3)["goal"])
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(obs, [0.0, 0.0])  # starts at the origin
    pos = np.zeros(2)
    rng = np.random.default_rng(0)
    for t in range(20):
        a = rng.uniform(-0.3, 0.3, size=2)  # beyond the ±0.1 limit: clipped
        obs, r, term, trunc, _ = env.step(a.astype(np.float32))
        pos = pos + np.clip(a.astype(np.float32), -0.1, 0.1)
        np.testing.assert_allclose(obs, pos, atol=1e-6)
        assert r == pytest.approx(-np.linalg.norm(pos - goal), abs=1e-6)  # distance after the move
        assert not term
        assert trunc == (t == 19), "20-step episodes through the registered time limit"


def test_registered_id_and_env_checker():
    env = gym.make("lpdt/PointRobot-v0", task_id=46)
    assert env.spec.max_episode_steps == 20
    np.testing.assert_allclose(env.unwrapped.goal, point_robot_goals()[46])
    check_env(env.unwrapped, skip_render_check=True)


def test_unknown_family_lists_known_ones():
    with pytest.raises(ValueError, match="known families: .*point_robot"):
        get_family("point-robot")
