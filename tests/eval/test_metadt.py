"""Meta-DT at test time: batched rollouts equal one-env rollouts; few-shot and zero-shot evaluation."""

from __future__ import annotations

import numpy as np
import pytest

import lpdt.eval.evaluate as ev
import lpdt.train.loop as loop
from lpdt.data.arrays import StateNorm
from lpdt.envs import get_family
from lpdt.envs.rollout import run_batched
from lpdt.methods.metadt.model import select_start
from lpdt.methods.metadt.policy import MetaDTPolicy, complementary_prompts
from lpdt.methods.metadt.sampler import episode_errors
from lpdt.runs import load_run
from tests.models.test_metadt import metadt_cfg, toy_store  # noqa: F401  (fixture)


@pytest.fixture
def trained(tmp_path, toy_store, monkeypatch):  # noqa: F811
    monkeypatch.setattr(ev, "load_prompts", toy_store.load_prompts)
    monkeypatch.setattr(ev, "check_task_params", lambda *a, **k: None)

    def make(*extra: str):
        run, model = loop.fit(metadt_cfg(tmp_path, "train.steps=6", "train.lr=3e-3", *extra), progress=False)
        _, cfg, info = load_run(run)
        return model.eval(), cfg, info
    return make


@pytest.mark.parametrize("mode", ["complementary", "none"])
def test_batched_rollout_equals_one_env_rollouts(trained, toy_store, mode):  # noqa: F811
    model, cfg, info = trained(f"model.metadt.prompt={mode}")
    fam = get_family("point_robot")
    norm = StateNorm.from_dict(info.norm)
    tasks, episodes = fam.test_tasks, 2
    windows = complementary_prompts(model, cfg, norm, toy_store.prompts, tasks, np.random.default_rng(0))

    def policy(ws):
        return MetaDTPolicy(model, ws, norm, info.rtg_scale, 0.0, cfg.model.context_len, fam.max_episode_steps,
                            fam.act_dim, horizon=cfg.model.metadt.horizon, use_prompt=mode != "none")

    batched = run_batched(fam, tasks, episodes, policy([windows[t] for t in tasks for _ in range(episodes)]), seed=3)
    single = np.array([[run_batched(fam, [t], 1, policy([windows[t]]), seed=3).returns[0, 0] for _ in range(episodes)]
                       for t in tasks])
    np.testing.assert_allclose(batched.returns, single, rtol=1e-5, atol=1e-5)
    assert len({round(float(r), 4) for r in batched.returns[:, 0]}) > 1  # the tasks' returns differ


def test_histories_in_the_policy_are_the_envs_own_last_transitions(trained):
    model, _, _ = trained("model.metadt.prompt=none")
    norm = StateNorm(np.zeros(2, np.float32), np.ones(2, np.float32))
    pol = MetaDTPolicy(model, [{"states": np.zeros((3, 2), np.float32), "actions": np.zeros((3, 2), np.float32),
                                "rtg": np.zeros(3, np.float32), "timesteps": np.zeros(3, np.int64),
                                "mask": np.zeros(3, np.int64)}] * 2, norm, 10.0, 0.0, 4, 20, 2, horizon=3,
                       use_prompt=False)
    pol.reset(2)
    obs = np.array([[0.0, 0.0], [1.0, 1.0]], np.float32)
    for t in range(3):
        a = pol.act(obs + t, t)
        pol.observe(np.array([-1.0 - t, -2.0 - t], np.float32))
    pol.record(obs + 3, 3)
    h = pol.histories(3)  # the last window step is t = 3: it sees steps 0, 1, 2
    np.testing.assert_array_equal(h["hist_states"][1, -1].numpy(), (obs[1] + np.arange(3)[:, None]))
    np.testing.assert_array_equal(h["hist_rewards"][0, -1, :, 0].numpy(), [-1.0, -2.0, -3.0])
    np.testing.assert_array_equal(h["hist_actions"][:, -1, -1].numpy(), a)
    assert float(h["hist_states"][:, 0].abs().sum()) == 0.0  # window step 0 sees nothing before the episode
    assert "prompt_states" not in pol.context(3)


def test_policy_histories_equal_the_samplers_for_a_replayed_episode():
    """Train/test parity: replaying a training episode through the policy gives, at every step, the same
    ``hist_*`` as the sampler builds for the window ending there (states normalised by the same,
    non-trivial norm)."""
    from lpdt.methods.metadt.policy import blank_window
    from lpdt.methods.metadt.sampler import MetaDTSampler, histories
    from tests.models.test_metadt import toy_data

    eps, prompts = toy_data([0, 1], n_eps=2, n_prompts=1)
    K, h = 4, 3
    s = MetaDTSampler(eps, prompts, [0, 1], horizon=h, context_len=K, prompt_len=3, batch_per_task=1,
                      rtg_scale=10.0)
    norm = s.norm
    assert not np.allclose(norm.mean, 0.0) and not np.allclose(norm.std, 1.0)
    e = 3  # task 1's second episode
    ep, tab = eps[1][1], s.data
    assert np.array_equal(tab.states[tab.ep_start[e]: tab.ep_start[e] + tab.ep_len[e]], ep.observations)
    pol = MetaDTPolicy(None, [blank_window(3, 2, 2)], norm, 10.0, 0.0, K, 20, 2, horizon=h, use_prompt=False)
    pol.reset(1)
    for t in range(len(ep)):
        pol.record(ep.observations[t][None], t)
        steps = np.arange(t - K + 1, t + 1)  # the window of K steps ending at t, left-padded
        want = histories(tab, tab.ep_start[e] + np.clip(steps, 0, None), steps >= 0, norm, h)
        got = pol.histories(t)
        for k in ("hist_states", "hist_actions", "hist_rewards"):
            np.testing.assert_allclose(got[k][0].numpy(), want[k], rtol=1e-5, atol=1e-6, err_msg=f"{k} at step {t}")
        pol.actions[:, t] = ep.actions[t]  # what the agent did, then what the env gave
        pol.observe(ep.rewards[t][None])
    assert np.abs(want["hist_states"]).sum() > 0


def test_evaluate_few_shot_uses_the_complementary_demo_window(trained, toy_store):  # noqa: F811
    """The prompt each evaluated env receives: in a demo of its task, the world model's highest-error window."""
    model, cfg, info = trained()
    ecfg = loop.replace(cfg.eval, episodes=2, seeds=(0,))
    got = []

    def capture(pol):  # the policy that is rolled out, as evaluate_model built it
        got.append({k: v.cpu().numpy() for k, v in pol.prompt.items()})
        return pol

    res = ev.evaluate_model(model, cfg, info, ecfg, wrap_policy=capture)
    assert res["metadt_prompt"] == "complementary" and len(res["timing"]["prompt_s"]) == 1
    tasks = [45, 46, 47, 48, 49]
    assert set(res["seeds"][0]["per_task"]) == set(tasks)
    (prompt,) = got
    assert prompt["prompt_timesteps"].shape == (len(tasks) * 2, 3)  # tasks x episodes, K* = 3
    norm = StateNorm.from_dict(info.norm)
    assert not np.allclose(norm.std, 1.0)  # a real normalisation: states are compared as the model reads them
    for i, t in enumerate(t for t in tasks for _ in range(2)):
        # the complementary windows of the task's demos (one of them was drawn)
        wins = []
        for ep in toy_store.prompts[t]:
            start = select_start(episode_errors(model.world, ep, norm, 3, 1.0), 3, 3)
            wins.append((start, norm.apply(ep.observations[start:start + 3])))
        assert prompt["prompt_mask"][i].all()
        assert any(int(prompt["prompt_timesteps"][i, 0]) == start and np.allclose(prompt["prompt_states"][i], states,
                                                                                     atol=1e-5)
                   for start, states in wins), (
            f"env {i} (task {t}) got the prompt window at steps {prompt['prompt_timesteps'][i].tolist()}, not "
            f"the highest-error window of a demo (starts {[w[0] for w in wins]})")
    # both episodes of a task share its window
    np.testing.assert_array_equal(prompt["prompt_timesteps"][0::2], prompt["prompt_timesteps"][1::2])


def test_evaluate_zero_shot_runs_without_a_prompt(trained, monkeypatch):
    model, cfg, info = trained("model.metadt.prompt=none")
    seen = []
    real = model.forward

    def spy(batch, with_reg=True):
        seen.append("prompt_states" in batch)
        return real(batch, with_reg)

    monkeypatch.setattr(model, "forward", spy)
    res = ev.evaluate_model(model, cfg, info, loop.replace(cfg.eval, episodes=1, seeds=(0,)))
    assert res["metadt_prompt"] == "none" and seen and not any(seen)


def test_evaluate_with_own_rollouts_spends_a_reported_budget(trained, toy_store):  # noqa: F811
    """eval.metadt_prompt_source=own (Meta-DT's code): prompts come from prompt-free rollouts, not the demos."""
    from lpdt.methods.metadt.policy import own_rollout_prompts

    model, cfg, info = trained()
    ecfg = loop.replace(cfg.eval, episodes=1, seeds=(0,), metadt_prompt_source="own", metadt_own_episodes=2)
    res = ev.evaluate_model(model, cfg, info, ecfg)
    assert res["metadt_prompt_source"] == "own" and res["online_episodes_per_task"] == 2
    assert res["seeds"][0]["online_episodes_used"] == 5 * 2 == res["online_episodes_used"]
    fam = get_family("point_robot")
    norm = StateNorm.from_dict(info.norm)
    wins, used = own_rollout_prompts(model, cfg, ecfg, fam, norm, info.rtg_scale, 0.0, [45], np.random.default_rng(0),
                                     0)
    w = wins[45]
    assert used == 2 and w["mask"].all() and 3 <= int(w["timesteps"][0]) <= 20 - 3
    demo_states = np.concatenate([ep.observations for ep in toy_store.prompts[45]])
    assert not any(np.allclose(w["states"][0], s) for s in demo_states)  # not a demonstration's state
    np.testing.assert_allclose(np.diff(w["states"], axis=0), w["actions"][:-1].clip(-0.1, 0.1), atol=1e-5)


def test_own_rollout_prompt_comes_from_one_of_the_3_best_episodes(trained, monkeypatch):
    """eval.metadt_prompt_source=own: of 6 own episodes with known, distinct returns, the window is cut
    from one of the 3 best (never from the 3 worst), whatever the draw among them."""
    import lpdt.methods.metadt.policy as em

    model, cfg, info = trained()
    ecfg = loop.replace(cfg.eval, episodes=1, seeds=(0,), metadt_prompt_source="own", metadt_own_episodes=6)
    fam = get_family("point_robot")
    norm = StateNorm.from_dict(info.norm)
    speed = np.array([0.02, 0.1, 0.05, 0.0, 0.08, 0.03])  # env i walks straight to the goal at speed[i]
    goal = np.asarray(fam.task_params(45)["goal"], np.float32)
    step = (speed[:, None] * (goal / np.linalg.norm(goal))[None]).astype(np.float32)  # [6, 2]
    seen = {}
    real_run = em.run_batched

    def scripted_run(fam_, tasks, n, pol, seed, **kw):
        def act(obs, t):  # the policy keeps its history as usual; only its actions are scripted
            pol.record(obs, t)
            pol.actions[:, t] = step
            return step.copy()

        pol.act = act
        res = real_run(fam_, tasks, n, pol, seed, **kw)
        seen["returns"] = res.returns[0].copy()
        seen["eps"] = pol.episodes(list(tasks) * n)
        return res

    monkeypatch.setattr(em, "run_batched", scripted_run)
    chosen = set()
    for draw in range(6):
        wins, used = em.own_rollout_prompts(model, cfg, ecfg, fam, norm, info.rtg_scale, 0.0, [45],
                                            np.random.default_rng(draw), 0)
        w, returns = wins[45], seen["returns"]
        assert used == 6 and len(set(np.round(returns, 6))) == 6  # six different returns
        start = int(w["timesteps"][0])
        src = [k for k, ep in enumerate(seen["eps"]) if np.allclose(ep.observations[start:start + 3], w["states"])]
        assert len(src) == 1, f"the window matches own episodes {src}"
        rank = int(np.sum(returns > returns[src[0]]))  # 0: the best episode
        assert rank < 3, f"the prompt came from own episode {src[0]} (return {returns[src[0]]:.2f}, rank {rank} of " \
                         f"{np.round(np.sort(returns)[::-1], 2).tolist()}), not one of the 3 best"
        chosen.add(src[0])
    assert len(chosen) > 1  # the draw does pick among the best, not always the same one


def test_own_rollout_results_are_saved_beside_the_demo_results(tmp_path, toy_store, monkeypatch):  # noqa: F811
    monkeypatch.setattr(ev, "load_prompts", toy_store.load_prompts)
    monkeypatch.setattr(ev, "check_task_params", lambda *a, **k: None)
    monkeypatch.setattr(ev, "reference_returns", lambda *a, **k: None)
    run = loop.train(metadt_cfg(tmp_path, "train.steps=2", "eval.episodes=1", "eval.seeds=[0]"), progress=False)
    _, cfg, _ = load_run(run)
    ev.evaluate_run(run, device="cpu")
    ev.evaluate_run(run, loop.replace(cfg.eval, metadt_prompt_source="own", metadt_own_episodes=1), device="cpu")
    assert sorted(p.name for p in (run / "eval").iterdir()) == ["last.json", "last_own.json"]


def test_own_rollouts_condition_each_env_on_its_own_tasks_target(trained, monkeypatch):
    """eval.target=dataset_max gives one target per test task; the own rollouts run n envs per task, task-major
    (task 0's n envs, then task 1's), so each env's target is its task's, repeated n times, not the list tiled."""
    import lpdt.methods.metadt.policy as em

    model, cfg, info = trained()
    ecfg = loop.replace(cfg.eval, episodes=1, seeds=(0,), metadt_prompt_source="own", metadt_own_episodes=2)
    fam = get_family("point_robot")
    seen = {}

    class Stop(Exception):
        pass

    def spy(model_, prompts, norm, rtg_scale, target, *a, **k):
        seen["target"] = np.asarray(target).tolist()
        seen["envs"] = len(prompts)
        raise Stop

    monkeypatch.setattr(em, "MetaDTPolicy", spy)
    with pytest.raises(Stop):
        em.own_rollout_prompts(model, cfg, ecfg, fam, StateNorm.from_dict(info.norm), info.rtg_scale,
                               np.array([-5.0, -7.0, -9.0], np.float32), [45, 46, 47], np.random.default_rng(0), 0)
    assert seen == {"target": [-5.0, -5.0, -7.0, -7.0, -9.0, -9.0], "envs": 6}
