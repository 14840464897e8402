import numpy as np
import torch

from lpdt.data.arrays import StateNorm, returns_to_go
from lpdt.envs import get_family
from lpdt.envs.rollout import RandomPolicy, run_batched
from lpdt.methods.dt.policy import DTPolicy, prompt_window
from tests.conftest import make_episodes


class ConstantPolicy:
    def __init__(self, a):
        self.a = np.asarray(a, np.float32)

    def reset(self, n):
        self.n = n

    def act(self, obs, t):
        return np.tile(self.a, (self.n, 1))

    def observe(self, rewards):
        pass


def test_batched_rollout_returns_match_hand_computation():
    fam = get_family("point_robot")
    tasks = fam.test_tasks[:2]
    res = run_batched(fam, tasks, episodes=3, policy=ConstantPolicy([0.5, -0.05]), seed=0)
    assert res.returns.shape == (2, 3)
    for i, t in enumerate(tasks):
        goal = np.array(fam.task_params(t)["goal"])
        pos, ret = np.zeros(2), 0.0
        for _ in range(fam.max_episode_steps):
            pos = pos + np.array([0.1, -0.05])  # 0.5 is clipped to 0.1
            ret -= np.linalg.norm(pos - goal)
        np.testing.assert_allclose(res.returns[i], ret, rtol=1e-5)
    assert np.isclose(res.score, res.returns.mean())


class SpyModel(torch.nn.Module):
    """Records every batch; predicts a fixed action."""

    def __init__(self, act_dim):
        super().__init__()
        self.calls, self.act_dim = [], act_dim

    def forward(self, batch, with_reg=True):
        self.calls.append({k: v.clone() for k, v in batch.items()})
        B, K = batch["states"].shape[:2]
        return {"action": torch.full((B, K, self.act_dim), 0.05)}


def test_dt_policy_one_forward_per_step_windows_and_returns_to_go():
    fam = get_family("point_robot")
    tasks = fam.test_tasks
    eps = make_episodes(tasks, n_eps=1, T=20, obs_dim=2, act_dim=2)
    rng = np.random.default_rng(0)
    prompts = [prompt_window(eps[t][0], 5, rng) for t in tasks for _ in range(4)]
    norm = StateNorm(np.array([0.1, -0.2], np.float32), np.array([2.0, 0.5], np.float32))
    model = SpyModel(2)
    K = 6
    pol = DTPolicy(model, prompts, norm, rtg_scale=10.0, target=0.0, context_len=K, max_steps=20, act_dim=2)
    res = run_batched(fam, tasks, episodes=4, policy=pol, seed=1)
    assert len(model.calls) == fam.max_episode_steps, "one batched forward per env step"
    assert all(c["states"].shape == (20, K, 2) for c in model.calls)
    # at step t the last window slot is the current normalised state; earlier slots are padding
    b3 = model.calls[3]
    assert b3["mask"][0].tolist() == [0, 0, 1, 1, 1, 1]
    assert b3["timesteps"][0].tolist() == [0, 0, 0, 1, 2, 3]
    pos = np.array([0.05, 0.05]) * 3
    np.testing.assert_allclose(b3["states"][0, -1].numpy(), (pos - norm.mean) / norm.std, rtol=1e-5)
    # returns-to-go: start at target/scale, subtract each reward/scale
    goal = np.array(fam.task_params(tasks[0])["goal"])
    r = [-np.linalg.norm(np.array([0.05, 0.05]) * (i + 1) - goal) for i in range(3)]
    expect = [0.0, -r[0] / 10, -(r[0] + r[1]) / 10, -(r[0] + r[1] + r[2]) / 10]
    np.testing.assert_allclose(b3["rtg"][0, -4:, 0].numpy(), expect, rtol=1e-5, atol=1e-6)
    # the prompt is the one given, normalised, and each env keeps its own
    np.testing.assert_allclose(b3["prompt_states"][0].numpy(),
                               (prompts[0]["states"] - norm.mean) / norm.std * prompts[0]["mask"][:, None], rtol=1e-5)
    assert res.returns.shape == (5, 4)


def test_prompt_window_is_inside_the_episode_with_its_own_returns_to_go():
    ep = make_episodes([3], n_eps=1, T=12)[3][0]
    rng = np.random.default_rng(2)
    for _ in range(20):
        w = prompt_window(ep, 5, rng)
        steps = w["timesteps"]
        assert w["mask"].all() and np.all(np.diff(steps) == 1)
        np.testing.assert_allclose(w["rtg"], returns_to_go(ep.rewards)[steps])
    short = make_episodes([3], n_eps=1, T=3)[3][0]
    w = prompt_window(short, 5, rng)
    assert w["mask"].tolist() == [0, 0, 1, 1, 1]


def test_random_policy_within_bounds():
    p = RandomPolicy(np.array([-0.1, -0.1]), np.array([0.1, 0.1]), seed=0)
    p.reset(7)
    a = p.act(np.zeros((7, 2)), 0)
    assert a.shape == (7, 2) and (np.abs(a) <= 0.1).all()
