"""Meta-World ML1 families: reach and ml1/<task> (docs/design.md, §5)."""

from __future__ import annotations

import json
import pickle
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest

metaworld = pytest.importorskip("metaworld")

from gymnasium.utils.env_checker import check_env  # noqa: E402

import lpdt.envs as envs  # noqa: E402
from lpdt.envs import get_family  # noqa: E402
from lpdt.envs.metaworld import ML1_SEED, ReachFamily  # noqa: E402


def test_reach_protocol() -> None:
    fam = get_family("reach")
    assert (fam.name, fam.obs_dim, fam.act_dim, fam.max_episode_steps) == ("reach", 39, 4, 500)
    assert fam.train_tasks == list(range(15)) and fam.test_tasks == list(range(15, 20))
    assert (fam.rtg_scale, fam.eval_target, fam.env_id) == (500.0, 5000.0, "lpdt/Reach-v0")
    assert fam.sac_steps == 1_000_000
    with pytest.raises(ValueError):
        fam.task_params(20)
    json.dumps(fam.describe())


def test_ml1_family_by_name() -> None:
    fam = get_family("ml1/pick-place-v3")
    assert fam.name == "ml1/pick-place-v3"
    assert (fam.obs_dim, fam.act_dim, fam.max_episode_steps) == (39, 4, 500)
    assert fam.train_tasks == list(range(45)) and fam.test_tasks == list(range(45, 50))
    assert (fam.rtg_scale, fam.eval_target) == (500.0, 5000.0)
    env = fam.make_env(49)
    try:
        assert env.spec.id == "lpdt/ML1-v0" and env.spec.max_episode_steps == 500
        assert env.spec.kwargs["task_name"] == "pick-place-v3"
        # the spec alone recreates the task (what datasets rely on)
        again = gym.make(env.spec)
        assert np.array_equal(again.unwrapped.goal, env.unwrapped.goal)
        again.close()
        obs, info = env.reset(seed=0)
        assert obs.shape == (39,) and obs.dtype == np.float64 and env.observation_space.contains(obs)
        assert info["goal"].tolist() == fam.task_params(49)["goal"]
    finally:
        env.close()


def test_unknown_ml1_task() -> None:
    with pytest.raises(ValueError, match="nonexistent-v3.*reach-v3"):
        get_family("ml1/nonexistent-v3")


@pytest.mark.parametrize("name", ["reach", "ml1/pick-place-v3"])
def test_env_checker(name: str) -> None:
    fam = get_family(name)
    env = fam.make_env(fam.test_tasks[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # infinite / degenerate (hidden goal) Box bounds are Meta-World's
        check_env(env.unwrapped, skip_render_check=True)  # no display here
    env.close()


def test_goal_kept_across_resets_and_distinct_between_tasks() -> None:
    fam = get_family("reach")
    env = fam.make_env(3)
    u = env.unwrapped
    first, _ = env.reset(seed=0)
    goal = u._env._target_pos.copy()
    env.action_space.seed(0)
    for seed in (1, None, 7):
        for _ in range(20):
            env.step(env.action_space.sample())
        obs, info = env.reset(seed=seed)
        np.testing.assert_array_equal(u._env._target_pos, goal)
        np.testing.assert_array_equal(info["goal"], goal)
        np.testing.assert_array_equal(obs, first)  # same initial state, too
    env.close()
    goals = np.array([fam.task_params(t)["goal"] for t in fam.all_tasks])
    assert len(np.unique(goals, axis=0)) == len(goals) == 20
    env2 = fam.make_env(4)
    assert not np.allclose(env2.unwrapped.goal, goal)
    env2.close()


def test_task_params_fixed_seed_and_in_range() -> None:
    fam = ReachFamily()
    goals = [fam.task_params(t)["goal"] for t in fam.all_tasks]
    assert all(isinstance(x, float) for g in goals for x in g)
    # independent rebuild from the same seed: reach's goal is the last 3 entries of its task vector
    bench = metaworld.ML1("reach-v3", seed=ML1_SEED)
    for t, g in enumerate(goals):
        rand_vec = pickle.loads(bench.train_tasks[t].data)["rand_vec"]
        np.testing.assert_allclose(g, rand_vec[3:], atol=1e-12)
    low, high = np.array([-0.1, 0.8, 0.05]), np.array([0.1, 0.9, 0.3])
    assert np.all((np.array(goals) >= low) & (np.array(goals) <= high))


def test_reward_is_metaworlds_own_and_500_steps() -> None:
    fam = get_family("reach")
    env = fam.make_env(16)
    bench = metaworld.ML1("reach-v3", seed=ML1_SEED)
    raw = bench.train_classes["reach-v3"]()
    raw.set_task(bench.train_tasks[16])
    obs, _ = env.reset(seed=0)
    raw_obs, _ = raw.reset()
    np.testing.assert_allclose(obs, raw_obs)
    rng = np.random.default_rng(0)
    for t in range(1, 501):
        a = rng.uniform(-1, 1, size=4).astype(np.float32)
        obs, reward, terminated, truncated, _ = env.step(a)
        raw_obs, raw_reward, *_ = raw.step(a)
        if t <= 10:
            np.testing.assert_allclose(obs, raw_obs)
            assert reward == pytest.approx(float(raw_reward), abs=1e-6)
        assert not terminated
        assert truncated == (t == 500)
    env.close()
    raw.close()


def test_missing_metaworld_gives_install_hint(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(envs, "_CACHE", {})
    monkeypatch.setitem(sys.modules, "metaworld", None)  # import metaworld -> ImportError
    monkeypatch.delitem(sys.modules, "lpdt.envs.metaworld", raising=False)
    for name in ("reach", "ml1/pick-place-v3"):
        with pytest.raises(ImportError, match="requirements/envs.txt"):
            get_family(name)
