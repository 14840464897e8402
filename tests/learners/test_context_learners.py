"""CORRO and CSRO as learners: stages, what each stage trains and freezes, save -> load, resume, evaluation.

The math of their pieces is tested in tests/models/test_corro.py, test_csro.py; here: the wiring.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import lpdt.train.loop as loop
from lpdt.config import make_config
from lpdt.learners import get_learner
from lpdt.methods.context.common import ContextSampler, TransitionTable, context_of, episode_transitions
from lpdt.runs import load_run
from tests.conftest import point_episodes

TINY = {
    "corro": ["model.corro.cvae_steps=4", "model.corro.encoder_steps=4", "model.corro.hidden=[16,16]",
              "model.corro.encoder_hidden=[8]", "model.corro.batch_size=8", "model.corro.meta_batch=4",
              "model.corro.encoder_batch_size=6", "model.corro.negatives_n=3", "model.corro.stage_log_every=2"],
    "csro": ["model.csro.hidden=[16,16]", "model.csro.encoder_hidden=[8]", "model.csro.club_hidden=[8]",
             "model.csro.batch_size=8", "model.csro.context_batch=6", "model.csro.meta_batch=4"],
}


def _cfg(tmp_path, variant, *extra):
    return make_config(overrides=[f"runs_dir={tmp_path}/runs", f"name={variant}", f"model.variant={variant}",
                                  "train.steps=6", "train.log_every=2", "train.ckpt_every=3", *TINY[variant], *extra])


def test_episode_transitions_take_the_next_state_and_the_final_observation():
    ep = point_episodes([0], n_eps=1, T=4)[0][0]
    tr = episode_transitions(ep)
    np.testing.assert_array_equal(tr["next_obs"][:-1], ep.observations[1:])
    np.testing.assert_array_equal(tr["next_obs"][-1], ep.last_observation)
    assert tr["rew"].shape == (4, 1) and tr["done"].sum() == 0
    ep.terminated = True
    assert episode_transitions(ep)["done"][-1, 0] == 1.0


def test_context_sampler_draws_distinct_tasks_and_their_own_transitions():
    eps = point_episodes(range(6), n_eps=2, T=5)
    for t, es in eps.items():  # mark each task's data by its id
        for e in es:
            e.rewards[:] = t
    table = TransitionTable(eps, list(range(6)))
    s = ContextSampler(table, meta_batch=4, batch_size=7, context="episode", seed=0)
    b = s.sample()
    assert len(set(b["task"].tolist())) == 4 and b["obs"].shape == (4, 7, 2) and b["ctx_obs"].shape == (4, 5, 2)
    for row, i in enumerate(b["task"]):
        assert (b["rew"][row] == i).all() and (b["ctx_rew"][row] == i).all()
    # a whole episode is a contiguous span of one episode
    ep_ctx = b["ctx_obs"][0]
    assert any(np.array_equal(ep_ctx, e.observations) for e in eps[int(b["task"][0])])
    u = ContextSampler(table, 10, 3, "uniform", context_batch=9, seed=0).sample()
    assert u["obs"].shape[0] == 6 and u["ctx_obs"].shape == (6, 9, 2)  # meta_batch capped at the task count
    state = s.rng_state()
    again = s.sample()
    s.set_rng_state(state)
    np.testing.assert_array_equal(s.sample()["obs"], again["obs"])


@pytest.mark.parametrize(("variant", "extra"),
                         [("corro", ()), ("csro", ()), ("corro", ("model.corro.codes=standardised",))])
def test_train_then_load_gives_identical_actions_and_eval_runs(tmp_path, point_data, variant, extra):
    from lpdt.eval.evaluate import evaluate_model

    cfg = _cfg(tmp_path, variant, *extra)
    run, model = loop.fit(cfg, progress=False)
    model.eval()
    recs = loop.read_metrics(run / "metrics.jsonl")
    main = [r for r in recs if r.get("step", 0) > 0 and "loss" in r]
    assert [r["step"] for r in main] == [2, 4, 6] and all(np.isfinite(r["loss"]) for r in main)
    params = json.loads((run / "params.json").read_text())
    assert params["transformer_trainable"] == 0 and params["trainable"] > 0 and params["actor"] > 0
    reloaded, saved_cfg, info = load_run(run)
    if extra:  # the code statistics travel with the checkpoint
        assert torch.equal(reloaded.code_std, model.code_std) and not torch.equal(model.code_std, torch.ones(5))
    ctx = [context_of([point_data[1][t][0]]) for t in (45, 46)]
    obs = np.random.default_rng(0).normal(0, 0.5, (2, 2)).astype(np.float32)
    acts = []
    for m in (model, reloaded):
        pol = get_learner(saved_cfg).make_policy(m, saved_cfg.model, saved_cfg.eval, ctx, None, 1.0, 0.0, 20, 2, "cpu")
        pol.reset(2)
        acts.append(pol.act(obs, 0))
    np.testing.assert_array_equal(acts[0], acts[1])
    # each env acts on its own context and observation: swapping both swaps the actions, and the two differ
    pol = get_learner(saved_cfg).make_policy(reloaded, saved_cfg.model, saved_cfg.eval, ctx[::-1], None, 1.0, 0.0,
                                             20, 2, "cpu")
    pol.reset(2)
    np.testing.assert_allclose(pol.act(obs[::-1].copy(), 0), acts[0][::-1], rtol=1e-5, atol=1e-6)
    assert not np.allclose(acts[0][0], acts[0][1])
    ecfg = loop.replace(saved_cfg.eval, episodes=1, seeds=(0, 1))
    res = evaluate_model(reloaded, saved_cfg, info, ecfg)
    assert res["variant"] == variant and res["tasks"] == [45, 46, 47, 48, 49]
    assert res["mean"] == pytest.approx(np.mean([s["score"] for s in res["seeds"]]))
    for s in res["seeds"]:  # a seed's score is the mean of its tasks' returns
        assert s["score"] == pytest.approx(np.mean([float(v) for v in s["per_task"].values()]))
    again = evaluate_model(reloaded, saved_cfg, info, ecfg)  # seeded: the same evaluation again
    assert [s["per_task"] for s in again["seeds"]] == [s["per_task"] for s in res["seeds"]]
    with pytest.raises(Exception, match="select"):
        evaluate_model(reloaded, saved_cfg, info, loop.replace(saved_cfg.eval, episodes=1, seeds=(0,), prompt="select"))


def test_corro_stages_freeze_the_encoder_and_cvae_and_the_main_stage_trains_the_aggregator(tmp_path, point_data):
    cfg = _cfg(tmp_path, "corro")
    learner = get_learner(cfg)
    sampler, info = loop.make_sampler(cfg)
    model = learner.build_model(cfg, info)
    init = {n: p.detach().clone() for n, p in model.named_parameters()}
    run = tmp_path / "runs" / "corro"
    run.mkdir(parents=True)
    learner.prepare(cfg, model, sampler, run, torch.device("cpu"), progress=False)
    after_stages = {n: p.detach().clone() for n, p in model.named_parameters()}
    moved = {n.split(".")[0] for n in init if not torch.equal(init[n], after_stages[n])}
    assert moved == {"encoder", "cvae"}  # the stages train those two and nothing else
    assert not any(p.requires_grad for p in model.encoder.parameters())
    assert not any(p.requires_grad for p in model.cvae.parameters())
    opt = learner.make_optimizer(model, cfg)
    update = learner.make_update(cfg, model, opt, torch.device("cpu"))
    update(sampler.sample_torch())
    moved = {n.split(".")[0] for n, p in model.named_parameters() if not torch.equal(after_stages[n], p)}
    assert moved == {"aggregator", "actor", "critic", "target_critic"}  # the target by Polyak averaging
    recs = loop.read_metrics(run / "metrics.jsonl")
    assert {r["stage"] for r in recs if "stage_train_s" in r} == {"cvae", "encoder"}
    assert any("contrastive_loss" in r for r in recs) and any("cvae_kl" in r for r in recs)
    # a second prepare (a resume) reloads the finished stages instead of training them again
    model2 = learner.build_model(cfg, info)
    learner.prepare(cfg, model2, sampler, run, torch.device("cpu"), progress=False)
    for n, p in model2.encoder.named_parameters():
        assert torch.equal(p, after_stages[f"encoder.{n}"])


def test_corro_reward_negatives_perturb_each_querys_own_reward_and_need_no_cvae(tmp_path, point_data, monkeypatch):
    """negatives=reward: every encoder step's negatives keep each query's (s, a, s') and draw its reward from
    r + N(0, reward_std²), negatives_n of them; no CVAE is built or trained."""
    import lpdt.methods.context.corro as cm

    calls = []
    real = cm.reward_randomisation_negatives

    def spy(s, a, r, s2, n, std=0.5, generator=None):
        out = real(s, a, r, s2, n, std=std, generator=generator)
        calls.append((r, s2, n, std, *out))
        return out

    monkeypatch.setattr(cm, "reward_randomisation_negatives", spy)
    cfg = _cfg(tmp_path, "corro", "model.corro.negatives=reward", "model.corro.reward_std=0.3",
               "model.corro.negatives_n=64")
    run, model = loop.fit(cfg, progress=False)
    assert model.cvae is None and not (run / "cvae").exists() and (run / "encoder" / "checkpoints").is_dir()
    c = cfg.model.corro
    assert len(calls) == c.encoder_steps
    for r, s2, n, std, r_neg, s2_neg in calls:
        assert (n, std) == (64, 0.3) and r_neg.shape == (c.encoder_batch_size, 64, 1)
        assert torch.equal(s2_neg, s2.unsqueeze(1).expand_as(s2_neg))  # the query's own next state
        noise = r_neg - r.reshape(-1, 1, 1)  # around the query's own reward
        assert abs(float(noise.mean())) < 0.1 and float(noise.std()) == pytest.approx(0.3, rel=0.25)


def test_csro_update_gives_each_part_only_its_own_loss(tmp_path, point_data):
    """No gradient from Q into the encoder: with its weights 0 the encoder does not move, the rest does."""
    cfg = _cfg(tmp_path, "csro", "model.csro.club_weight=0", "model.csro.focal_weight=0")
    learner = get_learner(cfg)
    sampler, info = loop.make_sampler(cfg)
    model = learner.build_model(cfg, info)
    opt = learner.make_optimizer(model, cfg)
    before = {n: p.detach().clone() for n, p in model.named_parameters()}
    alpha0 = float(model.penalty.value)
    parts, gnorm = learner.make_update(cfg, model, opt, torch.device("cpu"))(sampler.sample_torch())
    moved = {n.split(".")[0] for n, p in model.named_parameters() if not torch.equal(before[n], p)}
    assert moved == {"club", "actor", "qf", "vf", "vf_target", "dual"} and gnorm is None
    assert float(model.penalty.value) == pytest.approx(min(max(alpha0 + float(parts["divergence"]) - 0.05, 0), 2000),
                                                       rel=1e-5)
    cfg2 = _cfg(tmp_path, "csro")
    model2 = learner.build_model(cfg2, info)
    enc0 = {n: p.detach().clone() for n, p in model2.encoder.named_parameters()}
    learner.make_update(cfg2, model2, learner.make_optimizer(model2, cfg2), torch.device("cpu"))(sampler.sample_torch())
    assert any(not torch.equal(enc0[n], p) for n, p in model2.encoder.named_parameters())


def test_csro_without_brac_is_plain_sac(tmp_path, point_data):
    cfg = _cfg(tmp_path, "csro", "model.csro.brac=false")
    learner = get_learner(cfg)
    sampler, info = loop.make_sampler(cfg)
    model = learner.build_model(cfg, info)
    dual0 = {n: p.detach().clone() for n, p in model.dual.named_parameters()}
    parts, _ = learner.make_update(cfg, model, learner.make_optimizer(model, cfg), torch.device("cpu"))(
        sampler.sample_torch())
    assert "divergence" not in parts and all(torch.equal(dual0[n], p) for n, p in model.dual.named_parameters())


@pytest.mark.parametrize("variant", ["corro", "csro"])
def test_resume_reproduces_the_uninterrupted_losses(tmp_path, point_data, variant):
    full = loop.train(_cfg(tmp_path, variant, "name=full", "train.log_every=1"), progress=False)
    part = loop.train(_cfg(tmp_path, variant, "name=part", "train.log_every=1", "train.steps=3"), progress=False)
    loop.train(loop.resume_config(part, ["train.steps=6"]), resume=True, progress=False)

    def losses(run):
        return [r["loss"] for r in loop.read_metrics(run / "metrics.jsonl") if "loss" in r and r["step"] > 0]

    assert len(losses(full)) == 6 and losses(full) == pytest.approx(losses(part), rel=1e-5)


def test_run_names_and_hashes_ignore_other_learners_options(tmp_path):
    from lpdt.runs import config_hash

    base = ["model.variant=corro"]
    a = make_config(overrides=base)
    assert config_hash(a) == config_hash(make_config(overrides=[*base, "model.csro.z_dim=7", "model.metadt.horizon=9"]))
    assert config_hash(a) != config_hash(make_config(overrides=[*base, "model.corro.z_dim=7"]))
    dt = make_config()
    assert config_hash(dt) == config_hash(make_config(overrides=["model.corro.z_dim=7", "model.csro.brac=false"]))
    assert loop.run_name(a).startswith("point_robot_corro_expert-r1.0_")


def test_csro_own_protocol_explores_then_reports_the_last_episode(tmp_path, point_data, monkeypatch):
    """Point-robot (20-step episodes), 60 protocol steps, 1 exploration trajectory: 3 iterations, so 2
    explorations run (40 transitions per env), random actions while eval steps + t < 30, budget 2*3-1 = 5."""
    from lpdt.envs import get_family
    from lpdt.eval.evaluate import evaluate_model, result_label
    from lpdt.methods.context import csro as cs

    cfg = _cfg(tmp_path, "csro")
    sampler, info = loop.make_sampler(cfg)
    model = get_learner(cfg).build_model(cfg, info).eval()
    fam = get_family("point_robot")
    seen = []
    real = cs.ExplorePolicy

    class Spy(real):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            self.sent = []
            seen.append(self)

        def act(self, obs, t):
            self.sent.append(super().act(obs, t))
            return self.sent[-1]

    monkeypatch.setattr(cs, "ExplorePolicy", Spy)
    big = (lambda x: (torch.full((x.shape[0], 2), 50.0), torch.full((x.shape[0], 2), -20.0)))  # tanh(u) = 1
    monkeypatch.setattr(model.actor, "params", big)
    ecfg = loop.replace(cfg.eval, episodes=2, seeds=(0,), csro_context="own", csro_own_steps=60, csro_explore_trajs=1)
    contexts, budget = cs.explore_contexts(model, fam, [45, 46], ecfg, 0, "cpu")
    assert budget == 5 and len(contexts) == 4 and all(c["ctx_obs"].shape == (40, 2) for c in contexts)
    assert [p.start for p in seen] == [0, 20]
    first, second = (np.stack(p.actions, 1) for p in seen)  # [N, 20, act], the networks' units: [-1, 1]
    assert not np.allclose(first, 1.0) and np.abs(first).max() <= 1 and np.abs(first).max() > 0.5  # all random
    assert not np.allclose(second[:, :10], 1.0) and np.allclose(second[:, 10:], 1.0, atol=1e-4)  # then the policy
    np.testing.assert_allclose(np.stack(seen[1].sent, 1), 0.1 * second, rtol=1e-6)  # the env gets its own units
    np.testing.assert_allclose(contexts[0]["ctx_act"][20:], second[0])
    res = evaluate_model(model, cfg, info, ecfg)
    # 5 test tasks x 2 episodes; each env: 2 explorations + 2 evaluations + the last exploration before the reported one
    assert res["csro_context"] == "own" and res["online_episodes_used"] == 5 * 2 * 5
    assert res["online_episodes_per_task"] == 2 * 5 and res["timing"]["prompt_s"][0] > 0
    assert result_label(cfg, ecfg) == "last_own"
    with pytest.raises(Exception, match="csro_own_steps"):
        cs.explore_contexts(model, fam, [45], loop.replace(ecfg, csro_own_steps=20), 0, "cpu")


def test_corro_warns_when_its_encoder_ends_at_chance(tmp_path, point_data, monkeypatch, capsys):
    """After the encoder stage CORRO reads its own metrics (the stage's logged contrastive losses) through its
    registered caveats, and prints each as a warning; the caveat's rule is tested in tests/report."""
    from lpdt.methods.context import corro as co

    seen = []

    def spy(cfg, metrics):
        seen.append([r for r in metrics if r.get("stage") == "encoder" and "contrastive_loss" in r])
        return ["CORRO's encoder ended at chance (spy)"]

    monkeypatch.setattr(co, "corro_caveats", spy)
    cfg = _cfg(tmp_path, "corro", "model.corro.negatives=reward", "model.corro.encoder_steps=4",
               "model.corro.stage_log_every=2")
    learner = get_learner(cfg)
    sampler, info = loop.make_sampler(cfg)
    model = learner.build_model(cfg, info)
    run = tmp_path / "run"
    run.mkdir()
    learner.prepare(cfg, model, sampler, run, torch.device("cpu"), progress=False)
    assert [[r["stage_step"] for r in s] for s in seen] == [[2, 4]]
    assert f"warning: {run}: CORRO's encoder ended at chance (spy)" in capsys.readouterr().err
