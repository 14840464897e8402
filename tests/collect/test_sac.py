"""SAC: batched layers, task independence, log-prob, learning, SB3 path, checkpoint files."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from lpdt.collect.policy import Policy, load_task_checkpoints, rollout, save_task_checkpoints
from lpdt.collect.sac_ensemble import BatchedMLP, EnsembleSAC, squash_log_prob, train_ensemble
from lpdt.config import CollectConfig
from lpdt.envs import get_family
from lpdt.errors import DataError


@pytest.fixture
def fam():
    return get_family("point_robot")


def fill(agent: EnsembleSAC, n: int = 40, seed: int = 0) -> None:
    g = torch.Generator().manual_seed(seed)
    t, o, a = agent.n, agent.obs_dim, agent.act_dim
    for _ in range(n):
        agent.add(torch.randn(t, o, generator=g), torch.rand(t, a, generator=g) * 2 - 1,
                  torch.randn(t, generator=g), torch.randn(t, o, generator=g), torch.zeros(t))


def test_batched_mlp_equals_per_task_linear_stack() -> None:
    mlp = BatchedMLP(3, [5, 24, 24, 3], torch.Generator().manual_seed(0))
    x = torch.randn(3, 7, 5)  # [tasks, batch, in]
    out = mlp(x)
    for t in range(3):
        ref = nn.Sequential(nn.Linear(5, 24), nn.ReLU(), nn.Linear(24, 24), nn.ReLU(), nn.Linear(24, 3))
        with torch.no_grad():
            for lin, bl in zip([m for m in ref if isinstance(m, nn.Linear)], mlp.layers, strict=True):
                lin.weight.copy_(bl.weight[t].T)
                lin.bias.copy_(bl.bias[t, 0])
        torch.testing.assert_close(out[t], ref(x[t]))


def test_losses_do_not_leak_between_tasks() -> None:
    agent = EnsembleSAC(3, 5, 3, hidden=24, batch_size=9, capacity=64, seed=1)
    fill(agent)
    batch = agent.sample_batch()
    agent.critic_losses(batch)[0].backward()
    for p in agent.critic.parameters():
        g = p.grad.view(2, 3, -1)  # [critic, task, ...]
        assert g[:, 0].abs().sum() > 0 and g[:, 1:].abs().sum() == 0
    agent.zero_grad(set_to_none=True)
    agent.actor_losses(batch[0])[0].backward()
    for p in agent.actor_params:
        assert p.grad[0].abs().sum() > 0 and p.grad[1:].abs().sum() == 0


def test_full_update_of_one_task_ignores_the_others() -> None:
    """Different replay data in task 1 leaves task 0's parameters (actor, critics, targets) unchanged."""
    a = EnsembleSAC(2, 5, 3, hidden=24, batch_size=9, capacity=64, seed=5)
    b = EnsembleSAC(2, 5, 3, hidden=24, batch_size=9, capacity=64, seed=5)
    fill(a)
    fill(b)
    b.buf_rew[1] += 10.0
    b.buf_obs[1] *= 3.0
    for _ in range(3):
        a.update()
        b.update()
    for (name, pa), pb in zip(a.named_parameters(), b.parameters(), strict=True):
        rows = [0] if pa.shape[0] == 2 else [0, 2]  # actor: [T, ...]; critics: [2T, ...] (critic k of task t: k*T+t)
        other = [1] if pa.shape[0] == 2 else [1, 3]
        torch.testing.assert_close(pa[rows], pb[rows], msg=name)
        if "target" not in name:
            assert not torch.allclose(pa[other], pb[other]), name


def test_squash_log_prob_matches_torch() -> None:
    mu, log_std = torch.randn(4, 6, 2) * 0.5, torch.randn(4, 6, 2) * 0.3 - 0.5
    eps = torch.randn(4, 6, 2)
    u = mu + log_std.exp() * eps
    normal = torch.distributions.Normal(mu, log_std.exp())
    ref = (normal.log_prob(u) - torch.log(1 - torch.tanh(u) ** 2)).sum(-1)
    torch.testing.assert_close(squash_log_prob(u, eps, log_std), ref, atol=1e-4, rtol=1e-4)


def test_actor_checkpoint_matches_ensemble_actor(fam) -> None:
    agent = EnsembleSAC(3, 2, 2, hidden=24, seed=4)
    pol = Policy(agent.actor_state(), *fam.action_bounds())
    obs = np.random.default_rng(0).normal(size=(3, 5, 2)).astype(np.float32)
    with torch.no_grad():
        mu, _ = agent.actor_forward(torch.as_tensor(obs))
    for t in range(3):
        np.testing.assert_allclose(pol.act(obs[t], t, deterministic=True), 0.1 * np.tanh(mu[t].numpy()), atol=1e-6)
    stacked = Policy.stack([pol, pol])
    idx = np.array([0, 4, 1, 5, 2])
    got = stacked.act(np.repeat(obs[0, :1], 5, 0), idx, deterministic=True)
    np.testing.assert_allclose(got[1], got[2])  # rows 4 and 1 are both task 1
    np.testing.assert_allclose(got[3], got[4])  # rows 5 and 2 are both task 2
    np.testing.assert_allclose(got[0], pol.act(obs[0, :1], 0, deterministic=True)[0])
    noisy = pol.act(obs[0], 0, rng=np.random.default_rng(1))
    assert noisy.shape == (5, 2) and np.all(np.abs(noisy) <= 0.1 + 1e-7)


def test_checkpoint_schedule_and_file_round_trip(fam, tmp_path: Path) -> None:
    cfg = CollectConfig(learning_starts=10, batch_size=8, hidden=16, checkpoint_every=20)
    res = train_ensemble(fam, [3, 7], 50, cfg, seed=0, keep_episodes=2)
    assert res.steps == [20, 40, 50] and res.task_ids == [3, 7]
    assert [len(res.episodes[t]) for t in (3, 7)] == [2, 2] and len(res.episodes[3][0]) == 20
    path = tmp_path / "task-07.safetensors"
    save_task_checkpoints(path, 7, res.task_slice(1), res.episodes[7], res.low, res.high, {"fingerprint": {"a": 1}})
    ck = load_task_checkpoints(path)
    assert ck.steps == [20, 40, 50] and ck.meta["fingerprint"] == {"a": 1}
    for s in ck.steps:
        for k, v in ck.actor[s].items():
            torch.testing.assert_close(v, res.actor[s][k][1:2])
    np.testing.assert_array_equal(ck.episodes[1].actions, res.episodes[7][1].actions)
    np.testing.assert_array_equal(ck.episodes[1].last_observation, res.episodes[7][1].last_observation)
    path.write_bytes(b"garbage")
    with pytest.raises(DataError, match="unreadable"):
        load_task_checkpoints(path)


def test_ensemble_learns_point_robot(fam) -> None:
    torch.manual_seed(0)
    tasks = [0, 1, 2, 3]
    cfg = CollectConfig(learning_starts=100, batch_size=128, checkpoint_every=400)
    res = train_ensemble(fam, tasks, 1200, cfg, seed=0, keep_episodes=0)
    trained = rollout(Policy(res.actor[1200], res.low, res.high), fam, tasks, 2, False, [1, 2, 3, 4])
    mean_trained = np.mean([e.ret for row in trained for e in row])
    rng = np.random.default_rng(0)
    rand = []
    for t in tasks:
        env = fam.make_env(t)
        env.reset(seed=0)
        rand.append(sum(env.step(rng.uniform(-0.1, 0.1, 2))[1] for _ in range(20)))
    mean_random = float(np.mean(rand))
    assert mean_trained > mean_random + 6.0, (mean_trained, mean_random)
    goals = np.array([fam.task_params(t)["goal"] for t in tasks])
    final = np.array([row[0].last_observation for row in trained])
    assert np.mean(np.linalg.norm(final - goals, axis=1)) < 0.3  # it walks to the goal


def test_sb3_path_smoke(fam) -> None:
    from lpdt.collect.sac_sb3 import train_sb3

    cfg = CollectConfig(learning_starts=20, batch_size=16, hidden=16, checkpoint_every=20)
    res = train_sb3(fam, 2, 60, cfg, seed=0, keep_episodes=5)
    assert res.steps == [20, 40, 60] and len(res.episodes[2]) == 3
    ep = res.episodes[2][0]
    assert ep.observations.shape == (20, 2) and ep.actions.shape == (20, 2)
    np.testing.assert_array_equal(ep.observations[0], [0, 0])
    pol = Policy(res.actor[60], res.low, res.high)
    assert pol.act(np.zeros((4, 2)), 0, deterministic=True).shape == (4, 2)
    assert math.isfinite(rollout(pol, fam, [2], 1, True, [0])[0][0].ret)


def test_sb3_actor_export_matches_sb3_predict(fam) -> None:
    from stable_baselines3 import SAC

    from lpdt.collect.sac_sb3 import sb3_actor_state

    model = SAC("MlpPolicy", fam.make_env(0), policy_kwargs={"net_arch": [16, 16]}, seed=0, device="cpu")
    pol = Policy(sb3_actor_state(model), *fam.action_bounds())
    obs = np.random.default_rng(0).normal(size=(6, 2)).astype(np.float32)
    ref, _ = model.predict(obs, deterministic=True)
    np.testing.assert_allclose(pol.act(obs, 0, deterministic=True), ref, atol=1e-6)


def test_rollout_rows_of_the_same_task_get_their_own_envs(fam) -> None:
    pol = Policy(EnsembleSAC(1, 2, 2, hidden=16, seed=6).actor_state(), *fam.action_bounds())
    envs: dict = {}
    out = rollout(Policy.stack([pol, pol]), fam, [3, 3], 2, True, [0, 1], envs)
    assert len(envs[3]) == 4 and [len(row) for row in out] == [2, 2]
    assert all(len(e) == 20 and e.task_id == 3 for row in out for e in row)
    assert out[0][0].ret == pytest.approx(out[1][1].ret)  # deterministic: same policy, same return
    again = rollout(pol, fam, [3], 2, False, [7], envs)[0]
    assert [len(e) for e in again] == [20, 20]


def test_a_tiny_buffer_size_caps_the_ensemble_replay_and_updates_start_after_learning_starts(fam, monkeypatch) -> None:
    from lpdt.collect import sac_ensemble

    made: list = []

    class Recording(sac_ensemble.EnsembleSAC):
        def __init__(self, *a, **k) -> None:
            super().__init__(*a, **k)
            self.n_updates = 0
            made.append(self)

        def update(self):
            self.n_updates += 1
            return super().update()

    monkeypatch.setattr(sac_ensemble, "EnsembleSAC", Recording)
    cfg = CollectConfig(learning_starts=10, batch_size=8, hidden=16, checkpoint_every=20, buffer_size=16)
    train_ensemble(fam, [3, 7], 50, cfg, seed=0, keep_episodes=0)
    agent = made[0]
    assert agent.capacity == 16 and agent.size == 16 and tuple(agent.buf_obs.shape) == (2, 16, 2)  # [T, cap, obs]
    assert agent.pos == 50 % 16  # the ring wrapped: the oldest transitions were overwritten
    assert agent.n_updates == 40  # one gradient step per env step after the 10 random ones


def test_sb3_honours_buffer_size_and_learning_starts(fam, monkeypatch) -> None:
    import stable_baselines3

    from lpdt.collect.sac_sb3 import train_sb3

    made: list = []

    class Recording(stable_baselines3.SAC):
        def __init__(self, *a, **k) -> None:
            super().__init__(*a, **k)
            made.append(self)

    monkeypatch.setattr(stable_baselines3, "SAC", Recording)
    cfg = CollectConfig(learning_starts=20, batch_size=8, hidden=16, checkpoint_every=20, buffer_size=16)
    train_sb3(fam, 2, 60, cfg, seed=0, keep_episodes=0)
    model = made[0]
    assert model.replay_buffer.buffer_size == 16 and model.replay_buffer.full
    assert model.learning_starts == 20 and model._n_updates == 40


def test_rollout_noise_scale_interpolates_between_the_mean_and_the_policy(fam) -> None:
    pol = Policy(EnsembleSAC(1, 2, 2, hidden=16, seed=6).actor_state(), *fam.action_bounds())
    mean = rollout(pol, fam, [3], 2, True, [7])[0]
    full = rollout(pol, fam, [3], 2, False, [7])[0]
    one = rollout(pol, fam, [3], 2, False, [7], noise_scale=1.0)[0]
    zero = rollout(pol, fam, [3], 2, False, [7], noise_scale=0.0)[0]
    half = rollout(pol, fam, [3], 2, False, [7], noise_scale=0.5)[0]
    for a, b, c, d in zip(mean, full, one, zero, strict=True):
        np.testing.assert_array_equal(b.actions, c.actions)  # 1.0 is the policy as it is
        np.testing.assert_allclose(d.actions, a.actions, atol=1e-6)  # 0 is the mean action
    # the first step starts from the same state in every rollout: the half-noise action lies between
    # the mean and the full-noise one (tanh is monotone, the same draw z), strictly, per dimension
    a0, h0, f0 = mean[0].actions[0], half[0].actions[0], full[0].actions[0]
    assert np.all(np.abs(h0 - a0) < np.abs(f0 - a0)) and np.all(np.sign(h0 - a0) == np.sign(f0 - a0))


def test_rollout_records_whether_an_episode_ever_succeeded(fam) -> None:
    """An env that reports info["success"] (Meta-World) gives each episode ``success``: true when any step
    reported it; an env without the key leaves it None (and its datasets get no success rate)."""

    class Succeeds:  # a point_robot env reporting success at the 5th step only, in episodes whose seed is odd
        def __init__(self, env) -> None:
            self.env, self.t, self.odd = env, 0, False

        def reset(self, seed=None):
            self.t, self.odd = 0, bool(seed % 2)
            return self.env.reset(seed=seed)

        def step(self, a):
            o, r, te, tr, info = self.env.step(a)
            self.t += 1
            return o, r, te, tr, {**info, "success": float(self.odd and self.t == 5)}

    class Fam:
        def __getattr__(self, k):
            return getattr(fam, k)

        def make_env(self, t):
            return Succeeds(fam.make_env(t))

    pol = Policy(EnsembleSAC(1, 2, 2, hidden=16, seed=6).actor_state(), *fam.action_bounds())
    eps = rollout(pol, Fam(), [3], 6, True, [0])[0]
    assert [e.success for e in eps] == [bool(e.seed % 2) for e in eps] and len({e.success for e in eps}) == 2
    assert all(e.success is None for e in rollout(pol, fam, [3], 2, True, [0])[0])


class _CountingFamily:
    """A family whose envs count how many are open at once (make_env opens, close closes)."""

    def __init__(self, fam) -> None:
        self.fam, self.open, self.peak, self.made = fam, 0, 0, 0

    def __getattr__(self, k):
        return getattr(self.fam, k)

    def make_env(self, t):
        env, outer = self.fam.make_env(t), self
        outer.open += 1
        outer.made += 1
        outer.peak = max(outer.peak, outer.open)
        inner_close = env.close

        def close() -> None:
            outer.open -= 1
            inner_close()

        env.close = close
        return env


def _same_episodes(a, b) -> None:
    assert [len(row) for row in a] == [len(row) for row in b]
    for ra, rb in zip(a, b, strict=True):
        for ea, eb in zip(ra, rb, strict=True):
            assert (ea.seed, ea.task_id, ea.terminated) == (eb.seed, eb.task_id, eb.terminated)
            for k in ("observations", "actions", "rewards", "last_observation"):
                assert np.array_equal(getattr(ea, k), getattr(eb, k)), k


@pytest.mark.parametrize("family", ["cheetah_vel", "reach"])
def test_max_envs_bounds_the_open_envs_and_leaves_every_episode_as_it_was(family: str) -> None:
    """Rows run in groups of at most max_envs episodes; evicted envs are closed and made again, and each
    task's episodes (seeds, noise, observations) are bit-identical to one batch of every task at once."""
    fam = get_family(family)
    # a task may repeat (its rows get their own envs); Meta-World's 500-step episodes: fewer rows
    tasks, n_eps = ([0, 1, 1, 2], 3) if family == "cheetah_vel" else ([0, 1, 1], 1)
    pol = Policy.stack([Policy(EnsembleSAC(1, fam.obs_dim, fam.act_dim, hidden=16, seed=s).actor_state(),
                               *fam.action_bounds()) for s in range(len(tasks))])
    runs = {}
    for cap in (None, n_eps):
        counting, envs = _CountingFamily(fam), {}
        seeds = list(range(len(tasks)))
        first = rollout(pol, counting, tasks, 1, True, [s + 5 for s in seeds], envs, max_envs=cap)  # as in scoring
        second = rollout(pol, counting, tasks, n_eps, False, seeds, envs, noise_scale=0.5, max_envs=cap)
        runs[cap] = (first, second, counting, envs)
    (f0, s0, c0, _), (f1, s1, c1, envs1) = runs[None], runs[n_eps]
    _same_episodes(f0, f1)
    _same_episodes(s0, s1)
    assert c0.peak == len(tasks) * n_eps  # uncapped: every row's episodes at once
    assert c1.peak <= n_eps and c1.open < c1.made  # capped: a row at a time, envs closed to make room
    assert c1.open == sum(len(p) for p in envs1.values()) <= n_eps  # the cache holds what is open, no more


def test_max_envs_is_checked_and_not_part_of_the_data_fingerprint() -> None:
    from lpdt.collect.jobs import fingerprint
    from lpdt.config import to_dict
    from lpdt.errors import ConfigError

    with pytest.raises(ConfigError, match="max_envs"):
        CollectConfig(max_envs=0)
    assert fingerprint(to_dict(CollectConfig(max_envs=8)), 100) == fingerprint(to_dict(CollectConfig()), 100)
