"""Meta-DT: world model, task representation, complementary prompt (models/metadt.py).

The toy data are real point_robot dynamics (start at 0, move by the clipped action, reward
−‖p′ − g‖), so the reward depends on the task only through its goal: the world model can only
lower its loss by reading the goal off the history, and its representation must then tell goals apart.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lpdt.config import make_config
from lpdt.data.arrays import StateNorm
from lpdt.data.storage import Episode
from lpdt.envs import get_family
from lpdt.methods.metadt.model import (
    MetaDT,
    WorldModel,
    history_offsets,
    segment_scores,
    select_start,
    world_model_loss,
)


def walk(goal: np.ndarray, task: int, T: int, action) -> Episode:  # noqa: ANN001
    """A point_robot episode from the origin under ``action(pos)`` (the env's own dynamics and reward)."""
    pos, obs, acts, rews = np.zeros(2), [], [], []
    for _ in range(T):
        a = action(pos)
        obs.append(pos.copy())
        pos = pos + a
        acts.append(a)
        rews.append(-np.linalg.norm(pos - goal))
    return Episode(np.asarray(obs, np.float32), np.asarray(acts, np.float32), np.asarray(rews, np.float32), task,
                   last_observation=pos.astype(np.float32))


def toy_episode(goal: np.ndarray, task: int, rng: np.random.Generator, T: int = 20) -> Episode:
    """A noisy goal-seeking point_robot episode."""
    gain = rng.uniform(0.2, 1.0)
    return walk(goal, task, T, lambda pos: np.clip(gain * (goal - pos) + rng.normal(0, 0.05, 2), -0.1, 0.1))


def toy_data(tasks: list[int], n_eps: int = 4, n_prompts: int = 2, seed: int = 0):
    """point_robot-family episodes and prompt episodes of ``tasks``."""
    fam = get_family("point_robot")
    rng = np.random.default_rng(seed)
    goals = {t: np.asarray(fam.task_params(t)["goal"]) for t in tasks}
    eps = {t: [toy_episode(goals[t], t, rng) for _ in range(n_eps)] for t in tasks}
    prompts = {t: [toy_episode(goals[t], t, rng) for _ in range(n_prompts)] for t in tasks}
    return eps, prompts


class ToyStore:
    """``load_episodes`` / ``load_prompts`` over :func:`toy_data` for every point_robot task."""

    def __init__(self) -> None:
        self.eps, self.prompts = toy_data(list(range(50)))

    def load_episodes(self, data_dir, family, quality, tasks, ratio=1.0, verify=True):
        return {int(t): self.eps[int(t)] for t in tasks}

    def load_prompts(self, data_dir, family, tasks):
        return {int(t): self.prompts[int(t)] for t in tasks}


@pytest.fixture
def toy_store(monkeypatch):
    import lpdt.train.loop as loop

    store = ToyStore()
    monkeypatch.setattr(loop, "load_episodes", store.load_episodes)
    monkeypatch.setattr(loop, "load_prompts", store.load_prompts)
    monkeypatch.setattr(loop, "check_task_params", lambda *a, **k: None)
    return store


def metadt_cfg(tmp_path, *extra: str):
    """A tiny Meta-DT run: 1-layer scratch GPT-2 24 wide, K 4, K* 3, h 3, small world model."""
    return make_config(overrides=[
        f"runs_dir={tmp_path}/runs", "name=md", "model.variant=metadt", "train.steps=4", "train.batch_per_task=1",
        "train.warmup_steps=2", "train.log_every=1", "train.ckpt_every=2", "model.backbone.n_layer=1",
        "model.backbone.hidden=24", "model.backbone.n_head=3", "model.context_len=4", "model.prompt_len=3",
        "model.metadt.context_dim=6", "model.metadt.context_hidden=20", "model.metadt.horizon=3",
        "model.metadt.wm_steps=6", "model.metadt.wm_batch_size=64", "model.metadt.wm_log_every=2", *extra,
    ])


# --------------------------------------------------------------------------- the complementary prompt

def test_selection_picks_the_highest_error_window():
    err = np.zeros(20)
    err[[2]] = 50.0  # inside the first h steps: windows there are never candidates
    err[11:14] = [1.0, 5.0, 1.0]
    err[17] = 4.0
    assert select_start(err, 3, horizon=4) == 11  # window 11..13 sums to 7, the most of starts 4..17
    scores, first = segment_scores(err, 3, horizon=4)
    assert first == 4 and len(scores) == 20 - 3 - 4 + 1
    assert scores[11 - first] == pytest.approx(7.0) and scores.max() == pytest.approx(7.0)
    rng = np.random.default_rng(0)
    draws = [select_start(err, 3, 4, "proportional", rng) for _ in range(2000)]
    assert set(draws) <= {s for s in range(4, 18) if scores[s - 4] > 0}  # never a zero-error window
    assert max(set(draws), key=draws.count) in (11, 12, 13)


def test_sampler_prompt_is_the_world_models_worst_window(tmp_path, toy_store):
    import lpdt.train.loop as loop
    from lpdt.methods.metadt.sampler import episode_errors

    cfg = metadt_cfg(tmp_path)
    sampler, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info)
    sampler.set_world(model.world)
    batch = sampler.sample()
    # each prompt is the max-error window of some prompt episode of its own task
    for i, ti in enumerate(batch["task_index"][:12]):
        task = sampler.tasks[ti]
        got = batch["prompt_timesteps"][i]
        wins = [select_start(episode_errors(model.world, ep, sampler.norm, 3, 1.0), 3, 3)
                for ep in toy_store.prompts[task]]
        assert got[0] in wins and list(got) == list(range(got[0], got[0] + 3))
    assert len(set(batch["prompt_timesteps"][:, 0])) > 1  # not one fixed window for everyone


# --------------------------------------------------------------------------- world model

def random_walk_episode(goal: np.ndarray, task: int, rng: np.random.Generator, T: int = 20) -> Episode:
    """Uniform random actions: states and actions carry nothing of the task, only rewards do."""
    return walk(goal, task, T, lambda pos: rng.uniform(-0.1, 0.1, 2))


def test_world_model_loss_falls_and_representation_separates_unseen_tasks():
    """Train the world model on 45 tasks' random walks (the task is only in the rewards): its loss falls, and
    a probe on z tells the 5 unseen test tasks apart on held-out episodes far above chance and above the
    same probe on the untrained encoder."""
    from lpdt.methods.metadt.config import MetaDTConfig
    from lpdt.methods.metadt.sampler import MetaDTSampler, episode_transitions, to_torch

    h = 4
    mcfg = MetaDTConfig(context_dim=8, context_hidden=48, horizon=h)
    goals = np.array([get_family("point_robot").task_params(t)["goal"] for t in range(50)])
    rng = np.random.default_rng(5)
    eps = {t: [random_walk_episode(goals[t], t, rng) for _ in range(6)] for t in range(45)}
    sampler = MetaDTSampler(eps, eps, list(range(45)), horizon=h, context_len=4, prompt_len=3, batch_per_task=1,
                            rtg_scale=10.0)
    torch.manual_seed(0)
    untrained = WorldModel(2, 2, mcfg)
    world = WorldModel(2, 2, mcfg)
    world.load_state_dict(untrained.state_dict())
    opt = torch.optim.Adam(world.parameters(), lr=3e-3)
    brng = np.random.default_rng(0)
    losses = []
    for _ in range(400):
        batch = to_torch(sampler.world_batch(brng, 256), "cpu")
        loss, parts = world_model_loss(world(batch), batch, 1.0)
        opt.zero_grad()
        loss.backward()
        opt.step()
        losses.append(parts["wm_reward_mse"])
    assert np.mean(losses[-20:]) < 0.25 * np.mean(losses[:5]), (losses[:5], losses[-20:])

    def features(wm: WorldModel):  # z of steps >= h of 9 fresh episodes per test task; 6 fit the probe, 3 test it
        prng = np.random.default_rng(1)
        X, y, fit = [], [], []
        for k, t in enumerate(range(45, 50)):
            for e in range(9):
                ep = random_walk_episode(goals[t], t, prng)
                with torch.no_grad():
                    z = wm.encode(to_torch(episode_transitions(ep, sampler.norm, h), "cpu"))[h:]  # [T-h, c]
                X.append(z.numpy())
                y += [k] * len(z)
                fit += [e < 6] * len(z)
        X, y, fit = np.concatenate(X), np.asarray(y), np.asarray(fit)
        return X[fit], y[fit], X[~fit], y[~fit]

    acc, acc0 = _probe_accuracy(*features(world)), _probe_accuracy(*features(untrained))
    assert acc > 0.5 and acc > acc0 + 0.08, f"held-out probe accuracy {acc:.2f}, untrained {acc0:.2f} (chance 0.2)"


def _probe_accuracy(Xtr, ytr, Xte, yte) -> float:
    """A small MLP probe (seeded, full batch), accuracy on held-out episodes."""
    mu, sd = Xtr.mean(0), Xtr.std(0) + 1e-6
    xtr, xte = (torch.tensor((x - mu) / sd, dtype=torch.float32) for x in (Xtr, Xte))
    torch.manual_seed(0)
    n_cls = int(ytr.max()) + 1
    net = torch.nn.Sequential(torch.nn.Linear(xtr.shape[1], 64), torch.nn.ReLU(), torch.nn.Linear(64, n_cls))
    opt = torch.optim.Adam(net.parameters(), lr=0.01)
    for _ in range(300):
        loss = torch.nn.functional.cross_entropy(net(xtr), torch.tensor(ytr))
        opt.zero_grad()
        loss.backward()
        opt.step()
    with torch.no_grad():
        return float((net(xte).argmax(1).numpy() == yte).mean())


def test_probe_is_at_chance_on_noise():
    """The probe is not trivially perfect: features without task information sit near chance."""
    rng = np.random.default_rng(0)
    X = rng.normal(size=(400, 8))
    y = rng.integers(0, 5, 400)
    assert _probe_accuracy(X[:300], y[:300], X[300:], y[300:]) < 0.4


# --------------------------------------------------------------------------- the policy

def test_action_changes_with_the_representation(tmp_path, toy_store):
    import lpdt.train.loop as loop

    cfg = metadt_cfg(tmp_path, "train.steps=30", "train.lr=3e-3")
    run, model = loop.fit(cfg, progress=False)
    model.eval()
    sampler, _ = loop.make_sampler(cfg)
    sampler.set_world(model.world)
    batch = sampler.sample_torch()
    with torch.no_grad():
        z = model.contexts(batch)
        a = model({**batch, "contexts": z})["action"]
        same = model({**batch, "contexts": z.clone()})["action"]
        b = model({**batch, "contexts": z + 3.0 * torch.randn_like(z)})["action"]
    torch.testing.assert_close(a, same)
    assert (a - b).abs().max() > 1e-3, "the action ignores the task representation"


def test_no_prompt_batches_have_no_prompt_tokens(tmp_path, toy_store):
    import lpdt.train.loop as loop

    cfg = metadt_cfg(tmp_path, "model.metadt.no_prompt_steps=2")
    sampler, info = loop.make_sampler(cfg)
    sampler.set_world(loop.build_model(cfg, info).world)
    assert [("prompt_states" in sampler.sample()) for _ in range(4)] == [False, False, True, True]
    zs, _ = loop.make_sampler(metadt_cfg(tmp_path, "model.metadt.prompt=none"))
    assert "prompt_states" not in zs.sample() and "hist_states" in zs.sample()


def test_histories_are_the_previous_transitions_of_the_same_episode(tmp_path, toy_store):
    import lpdt.train.loop as loop
    from lpdt.methods.metadt.sampler import histories

    cfg = metadt_cfg(tmp_path)
    sampler, _ = loop.make_sampler(cfg)
    tab = sampler.data
    ep = 5
    idx = tab.ep_start[ep] + np.arange(4)  # steps 0..3 of episode 5
    norm = StateNorm(np.array([0.5, -1.0], np.float32), np.array([2.0, 0.25], np.float32))  # not the identity
    h = histories(tab, idx, np.ones(4, bool), norm, 3)
    assert np.all(h["hist_states"][0] == 0)  # step 0: nothing before it
    # step 3 sees steps 0, 1, 2, normalised as the policy's states are
    np.testing.assert_allclose(h["hist_states"][3], (tab.states[idx[:3]] - norm.mean) / norm.std, rtol=1e-6)
    assert not np.allclose(h["hist_states"][3], tab.states[idx[:3]])
    np.testing.assert_array_equal(h["hist_rewards"][2, :, 0], [0.0, tab.rewards[idx[0]], tab.rewards[idx[1]]])
    assert list(history_offsets(3)) == [-3, -2, -1]


def test_bad_metadt_config_is_one_clear_error():
    from lpdt.errors import ConfigError

    with pytest.raises(ConfigError, match="model.reg=none"):
        make_config(overrides=["model.variant=metadt", "model.reg=classifier", "model.metadt.prompt=none"])
    with pytest.raises(ConfigError, match="model.metadt.select"):
        make_config(overrides=["model.metadt.select=best"])
    with pytest.raises(ConfigError, match="model.metadt.horizon"):
        make_config(overrides=["model.metadt.horizon=0"])


def test_metadt_is_a_promptdt_with_a_frozen_world_model():
    cfg = make_config(overrides=["model.variant=metadt", "model.backbone.hidden=24", "model.backbone.n_head=3",
                                 "model.backbone.n_layer=1"]).model
    m = MetaDT(cfg, 2, 2, 20, 45)
    assert not any(p.requires_grad for p in m.world.parameters())
    assert not {id(p) for p in m.world.parameters()} & {id(p) for p in m.new_parameters()}


def test_sampler_proportional_draw_follows_the_window_scores():
    """The sampler's vectorised ∝-error draw (select=proportional): valid windows only, in proportion."""
    from lpdt.methods.metadt.sampler import MetaDTSampler

    eps, prompts = toy_data([0, 1], n_eps=1, n_prompts=1)
    s = MetaDTSampler(eps, prompts, [0, 1], horizon=2, select="proportional", context_len=4, prompt_len=3,
                      batch_per_task=1, rtg_scale=10.0)
    s.scores = np.array([[0.0, 3.0, 1.0, np.nan], [0.0, 0.0, 0.0, 0.0]])  # episode 1: all zero -> uniform
    s.first = np.array([2, 5])
    starts = s.prompt_starts(np.repeat([0, 1], 4000))
    a, b = starts[:4000], starts[4000:]
    assert set(a) == {3, 4} and abs((a == 3).mean() - 0.75) < 0.03
    assert set(b) == {5, 6, 7, 8} and abs((b == 5).mean() - 0.25) < 0.03
    s.select = "max"
    assert list(s.prompt_starts(np.array([0, 1]))) == [3, 5]
