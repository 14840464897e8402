"""CORRO's and CSRO's updates, wired as their methods say.

Each test pins one connection inside a learner's update or test protocol — what enters each network against the
batch (spies), loss values computed by hand through ``make_update`` with constant networks, the direction of one
step of a part on its own loss — so that a one-line mix-up (``obs`` for ``next_obs``, a swapped argument pair, a
flipped sign, an off-by-one) fails here even though training still runs and gives finite losses.
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
import torch
from torch import nn

import lpdt.train.loop as loop
from lpdt.data.arrays import to_torch
from lpdt.learners import get_learner
from lpdt.methods.context.common import TransitionTable, context_of, stack_contexts
from lpdt.methods.context.corro import contrastive_step, transition_scale
from lpdt.methods.context.csro_model import distance_metric_loss, dual_divergence
from lpdt.runs import load_run
from tests.conftest import point_episodes
from tests.learners.test_context_learners import _cfg

CPU = torch.device("cpu")


def _setup(tmp_path, variant, *extra):
    """A config, its learner, sampler, freshly built model and one update function."""
    cfg = _cfg(tmp_path, variant, *extra)
    learner = get_learner(cfg)
    sampler, info = loop.make_sampler(cfg)
    model = learner.build_model(cfg, info)
    update = learner.make_update(cfg, model, learner.make_optimizer(model, cfg), CPU)
    return cfg, sampler, model, update


def _record_inputs(module, calls):
    """Append a detached copy of every call's positional inputs to ``calls``."""
    module.register_forward_pre_hook(lambda m, args: calls.append([a.detach().clone() for a in args]))


def _on_actor_samples(actor, fn):
    """Call ``fn((action, log_prob))`` on every action the actor draws (``sample``: its forward's and the lean
    update's shared-trunk draws alike)."""
    real = actor.sample

    def spy(*args, **kwargs):
        out = real(*args, **kwargs)
        fn(out)
        return out

    actor.sample = spy


def _flat(batch, key):
    """``batch[key] [T, B, d]`` -> ``[T * B, d]``."""
    return batch[key].reshape(-1, batch[key].shape[-1])


def _per_row(z, batch):
    """Task vectors ``[T, z]`` -> one per transition of the batch ``[T * B, z]``."""
    return z.unsqueeze(1).expand(-1, batch["obs"].shape[1], -1).reshape(-1, z.shape[-1])


def _constant(net, value):
    """Make an ``mlp`` (ReLU layers, no output activation) output ``value`` whatever its input."""
    linears = [m for m in net.modules() if isinstance(m, nn.Linear)]
    with torch.no_grad():
        for lin in linears:
            lin.weight.zero_()
            lin.bias.zero_()
        linears[-1].bias.fill_(value)


def _reward_marked(n_tasks, n_eps=2, T=5):
    """Point-robot-shaped episodes whose every reward is the task's id."""
    eps = point_episodes(range(n_tasks), n_eps=n_eps, T=T)
    for t, es in eps.items():
        for e in es:
            e.rewards[:] = t
    return eps


# --------------------------------------------------------------------------------------------------------- CORRO


def test_corro_td_target_reads_the_next_state_and_the_critic_the_state(tmp_path, point_data):
    """CORRO's SAC: the target critic, and the actor drawing its a', see cat(s', z); the critic being fitted sees
    cat(s, z) with the data's actions; z is each row's task vector of its own context."""
    cfg, sampler, model, update = _setup(tmp_path, "corro")
    batch = sampler.sample_torch()
    with torch.no_grad():
        zt = _per_row(model.task_vector(batch), batch)
    calls = {"actor": [], "critic": [], "target_critic": []}
    for name, got in calls.items():
        _record_inputs(getattr(model, name), got)
    update(batch)
    x, x2 = torch.cat([_flat(batch, "obs"), zt], -1), torch.cat([_flat(batch, "next_obs"), zt], -1)
    assert not torch.allclose(x, x2)
    [(target_x, _)] = calls["target_critic"]
    torch.testing.assert_close(target_x, x2)
    torch.testing.assert_close(calls["actor"][0][0], x2)  # a' ~ π(· | s', z)
    critic_x, critic_a = calls["critic"][0]
    torch.testing.assert_close(critic_x, x)
    assert torch.equal(critic_a, _flat(batch, "act"))


def test_corro_contrastive_positive_is_another_transition_of_the_querys_task(tmp_path, point_data):
    """The encoder stage's InfoNCE: every query's positive is a transition of the query's own task (rewards mark
    the task here), drawn independently of it; the queries span several tasks."""
    cfg = _cfg(tmp_path, "corro", "model.corro.negatives=reward", "model.corro.encoder_batch_size=16")
    _, info = loop.make_sampler(cfg)
    model = get_learner(cfg).build_model(cfg, info)
    table = TransitionTable(_reward_marked(8), list(range(8)))
    calls = []
    _record_inputs(model.encoder, calls)
    loss = contrastive_step(model, table, cfg.model.corro, np.random.default_rng(0), CPU)
    assert torch.isfinite(loss) and len(calls) == 3  # the queries, the positives, the negatives
    (s_q, _, r_q, _), (s_p, _, r_p, _) = calls[:2]
    assert r_q.shape == (16, 1) and len(set(r_q.flatten().tolist())) > 2
    assert torch.equal(r_p, r_q)  # the query's task
    assert not torch.equal(s_p, s_q)  # another transition, not the query again


def test_corro_contrastive_negatives_fn_gets_each_querys_task_and_its_negatives_enter_the_encoder(tmp_path,
                                                                                                  point_data):
    """``contrastive_step(negatives_fn=...)`` (the benchmark's hook): the function gets the queries' tensors, each
    query's own task index (rewards mark the task here), ``negatives_n`` and a generator, and what it returns is the
    encoder's third input, at the query's own (s, a)."""
    cfg = _cfg(tmp_path, "corro", "model.corro.negatives=reward", "model.corro.encoder_batch_size=16")
    _, info = loop.make_sampler(cfg)
    model = get_learner(cfg).build_model(cfg, info)
    table = TransitionTable(_reward_marked(8), list(range(8)))
    seen, calls = [], []

    def negatives(q, task, n, gen):
        seen.append((q["rew"].clone(), np.asarray(task).copy(), n, gen))
        r = torch.full((len(task), n, 1), -7.0)
        return r, q["next_obs"].unsqueeze(1).expand(-1, n, -1) + 1.0

    _record_inputs(model.encoder, calls)
    contrastive_step(model, table, cfg.model.corro, np.random.default_rng(0), CPU, negatives_fn=negatives)
    [(r_q, task, n, gen)] = seen
    assert n == cfg.model.corro.negatives_n and isinstance(gen, torch.Generator)
    np.testing.assert_array_equal(r_q[:, 0].numpy(), task)  # each query's task index is its own
    (s_q, a_q, _, s2_q), _, (s_n, a_n, r_n, s2_n) = calls
    assert (r_n == -7.0).all() and torch.equal(s2_n, s2_q.unsqueeze(1).expand(-1, n, -1) + 1.0)
    assert torch.equal(s_n, s_q.unsqueeze(1).expand(-1, n, -1)) and torch.equal(a_n, a_q.unsqueeze(1).expand(-1, n, -1))


def test_corro_task_vector_ignores_the_padding_of_shorter_contexts(tmp_path, point_data):
    """Contexts of different lengths stacked into one padded batch (the evaluation policy's case) give each the
    task vector it has alone: the padding gets no attention weight."""
    _, _, model, _ = _setup(tmp_path, "corro")
    long, short = (context_of([point_episodes([t], n_eps=1, T=T, seed=t)[t][0]]) for t, T in ((0, 12), (1, 5)))
    both = to_torch(stack_contexts([long, short]), CPU)
    assert both["ctx_mask"].sum(1).tolist() == [12, 5]
    with torch.no_grad():
        z = model.task_vector(both)
        alone = [model.task_vector(to_torch(stack_contexts([c]), CPU))[0] for c in (long, short)]
    torch.testing.assert_close(z[0], alone[0])
    torch.testing.assert_close(z[1], alone[1])


def test_corro_standardised_codes_are_scaled_by_the_training_tasks_mean_codes(tmp_path, point_data):
    """codes=standardised: after the stages, the training tasks' mean codes (each task's transitions through the
    frozen encoder, averaged) standardised by the model's code_mean / code_std have mean 0 and std 1 in every
    dimension; the task vector is the aggregate of the standardised codes; a second prepare (a resume) sets the
    same statistics. codes=unit (the default) has no such buffers: its checkpoints are the ones before the option."""
    cfg = _cfg(tmp_path, "corro", "model.corro.codes=standardised", "model.corro.negatives=reward")
    learner = get_learner(cfg)
    sampler, info = loop.make_sampler(cfg)
    model = learner.build_model(cfg, info)
    run = tmp_path / "run"
    run.mkdir()
    learner.prepare(cfg, model, sampler, run, CPU, progress=False)
    with torch.no_grad():
        means = torch.stack([model.encoder(*(torch.from_numpy(d[k]) for k in ("obs", "act", "rew", "next_obs")))
                             .mean(0) for d in sampler.table.data])  # [n_tasks, z]
    scaled = (means - model.code_mean) / model.code_std
    assert float(model.code_std.min()) < 0.5  # unit codes vary little between tasks: the scale is not 1
    torch.testing.assert_close(scaled.mean(0), torch.zeros(means.shape[1]), atol=1e-5, rtol=0)
    torch.testing.assert_close(scaled.std(0, unbiased=False), torch.ones(means.shape[1]), atol=1e-4, rtol=0)
    batch = sampler.sample_torch()
    with torch.no_grad():
        codes = model.encoder(batch["ctx_obs"], batch["ctx_act"], batch["ctx_rew"], batch["ctx_next_obs"])
        want = model.aggregator((codes - model.code_mean) / model.code_std, batch["ctx_mask"])
        torch.testing.assert_close(model.task_vector(batch), want)
    again = learner.build_model(cfg, info)
    learner.prepare(cfg, again, sampler, run, CPU, progress=False)
    assert torch.equal(again.code_mean, model.code_mean) and torch.equal(again.code_std, model.code_std)
    plain = learner.build_model(_cfg(tmp_path, "corro"), info)
    assert not any(k.startswith("code_") for k in plain.state_dict())



def test_corro_standardised_inputs_enter_the_encoders_first_layer_at_zero_mean_and_unit_std(tmp_path, point_data):
    """inputs=standardised: prepare sets the encoder's input_mean / input_std to the per-column mean and std of
    cat(s, a, r, s') over every training transition (by hand here), a constant column counts std 1, the first
    layer sees (x - mean) / std in the contrastive stage and in the task vector alike, a save -> load keeps
    them, and inputs=raw (the default) has no such buffers and feeds x as it is."""
    cfg = _cfg(tmp_path, "corro", "model.corro.inputs=standardised", "model.corro.negatives=reward")
    learner = get_learner(cfg)
    sampler, info = loop.make_sampler(cfg)
    table = sampler.table
    for d in table.data:
        d["obs"][:, 1] = d["next_obs"][:, 1] = 0.25  # a constant input column (Cheetah's torso y)
    model = learner.build_model(cfg, info)
    run = tmp_path / "run"
    run.mkdir()
    learner.prepare(cfg, model, sampler, run, CPU, progress=False)
    x = np.concatenate([np.concatenate([d[k].reshape(len(d["rew"]), -1) for k in ("obs", "act", "rew", "next_obs")],
                                       1) for d in table.data]).astype(np.float64)
    want_std = x.std(0)
    want_std[1] = want_std[info.obs_dim + info.act_dim + 1 + 1] = 1.0  # the constant column, in s and in s'
    np.testing.assert_allclose(model.encoder.input_mean.numpy(), x.mean(0), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(model.encoder.input_std.numpy(), want_std, rtol=1e-5, atol=1e-6)
    seen = []
    _record_inputs(model.encoder.net[0], seen)
    batch = sampler.sample_torch()
    with torch.no_grad():
        model.task_vector(batch)
    raw = torch.cat([batch["ctx_obs"], batch["ctx_act"], batch["ctx_rew"], batch["ctx_next_obs"]], -1)
    torch.testing.assert_close(seen[-1][0], (raw - model.encoder.input_mean) / model.encoder.input_std)
    contrastive_step(model, table, cfg.model.corro, np.random.default_rng(0), CPU)
    for (inp,) in seen[1:]:  # the queries, the positives, the negatives: every one standardised
        assert float(inp.reshape(-1, inp.shape[-1]).mean(0).abs().max()) < 3.0
    trained = loop.fit(cfg, progress=False)[1]  # on the data as loaded (no constant column)
    loaded, _, _ = load_run(tmp_path / "runs" / cfg.name)
    mean, std = transition_scale(loop.make_sampler(cfg)[0].table)
    np.testing.assert_allclose(loaded.encoder.input_mean.numpy(), mean, rtol=1e-5, atol=1e-6)
    assert torch.equal(loaded.encoder.input_mean, trained.encoder.input_mean)
    assert torch.equal(loaded.encoder.input_std, trained.encoder.input_std)
    plain = learner.build_model(_cfg(tmp_path, "corro"), info)
    assert not any(k.startswith("encoder.input_") for k in plain.state_dict()) and not plain.encoder.standardise


# ---------------------------------------------------------------------------------------------------------- CSRO


def test_csro_policy_terms_read_q_at_the_policys_actions(tmp_path, point_data):
    """CSRO's V target and actor loss read min Q at the policy's fresh actions ã ~ π(· | s, z), the Q fit at the
    data's actions, both on cat(s, z)."""
    _, sampler, model, update = _setup(tmp_path, "csro")
    batch = sampler.sample_torch()
    with torch.no_grad():
        x = torch.cat([_flat(batch, "obs"), _per_row(model.task_vector(batch), batch)], -1)
    actions, q_calls = [], []

    def record_action(out):
        if torch.is_grad_enabled():  # the actor's own sample (the dual critic's are drawn without gradient)
            actions.append(out[0].detach().clone())

    _on_actor_samples(model.actor, record_action)
    _record_inputs(model.qf, q_calls)
    update(batch)
    assert len(actions) == 1 and len(q_calls) == 2
    (x_fit, a_fit), (x_pi, a_pi) = q_calls
    torch.testing.assert_close(x_fit, x)
    torch.testing.assert_close(x_pi, x)
    assert torch.equal(a_fit, _flat(batch, "act"))
    assert torch.equal(a_pi, actions[0]) and not torch.allclose(a_pi, a_fit)


def test_csro_q_loss_by_hand_with_constant_networks(tmp_path, point_data):
    """With Q1 ≡ 1, Q2 ≡ -2 and V̄ ≡ 3 the update's Q loss is Σ_i mean((Q_i - y)²) for
    y = reward_scale · r + γ (1 - d) V̄ (reward scale 5, γ 0.9)."""
    _, sampler, model, update = _setup(tmp_path, "csro", "model.csro.reward_scale=5", "model.csro.gamma=0.9")
    _constant(model.qf.q1, 1.0)
    _constant(model.qf.q2, -2.0)
    _constant(model.vf_target, 3.0)
    batch = sampler.sample_torch()
    y = 5.0 * batch["rew"] + 0.9 * (1.0 - batch["done"]) * 3.0
    expected = float(((1.0 - y) ** 2).mean() + ((-2.0 - y) ** 2).mean())
    parts, _ = update(batch)
    assert float(parts["q_mean"]) == pytest.approx(1.0)
    assert float(parts["q_loss"]) == pytest.approx(expected, rel=1e-5)


def test_csro_encoder_step_lowers_the_focal_loss(tmp_path, point_data):
    """The encoder descends FOCAL's distance metric: with only its term (CLUB weight 0), one update lowers the
    metric of the same batch's task vectors; the reported value is the one before the step."""
    _, sampler, model, update = _setup(tmp_path, "csro", "model.csro.club_weight=0", "model.csro.focal_weight=1",
                                       "model.csro.lr=1e-3")
    batch = sampler.sample_torch()

    def focal():
        with torch.no_grad():
            return float(distance_metric_loss(model.task_vector(batch), batch["task"]))

    before = focal()
    parts, _ = update(batch)
    assert float(parts["focal_loss"]) == pytest.approx(before, rel=1e-6)
    assert focal() < before


def test_csro_dual_step_raises_the_divergence_of_policy_from_data(tmp_path, point_data):
    """The dual critic ascends D(π ‖ β) = E[-softplus c(s, a_data) + log softplus c(s, a_π) + 1]: its loss is
    -D with the data's actions in the β slot and the policy's in the π slot (no penalty here), and one step
    raises D at those same actions (the rise alone cannot tell the slots apart: it is mostly common to both)."""
    _, sampler, model, update = _setup(tmp_path, "csro", "model.csro.dual_steps=1", "model.csro.gp_weight=0",
                                       "model.csro.dual_lr=1e-3")
    batch = sampler.sample_torch()
    with torch.no_grad():
        x = torch.cat([_flat(batch, "obs"), _per_row(model.task_vector(batch), batch)], -1)
    a = _flat(batch, "act")
    policy_actions = []

    def record_action(out):
        if not torch.is_grad_enabled():  # the dual critic's policy actions
            policy_actions.append(out[0].detach().clone())

    _on_actor_samples(model.actor, record_action)
    dual0 = copy.deepcopy(model.dual)
    parts, _ = update(batch)
    [a_pi] = policy_actions
    with torch.no_grad():
        before = float(dual_divergence(dual0, x, a, a_pi).mean())
        after = float(dual_divergence(model.dual, x, a, a_pi).mean())
        swapped = float(dual_divergence(dual0, x, a_pi, a).mean())
    assert abs(swapped - before) > 1e-3 * abs(before)  # the two slots are told apart at this tolerance
    assert float(parts["dual_loss"]) == pytest.approx(-before, rel=1e-5)
    assert after > before


def test_csro_own_protocol_recomputes_the_task_vector_after_the_explore_trajs_th_trajectory(tmp_path, point_data,
                                                                                            monkeypatch):
    """csro_explore_trajs=2, 80 protocol steps of 20-step episodes: 3 explorations; the first two act on the
    prior z = 0, the task vector is computed after trajectory 2 from trajectories 1-2 (40 transitions) and the
    third explores with it; after trajectory 3 it is recomputed from all 60 (the reported context)."""
    from lpdt.envs import get_family
    from lpdt.methods.context import csro as cs

    cfg = _cfg(tmp_path, "csro")
    _, info = loop.make_sampler(cfg)
    model = get_learner(cfg).build_model(cfg, info).eval()
    seen, encoded = [], []
    real = cs.ExplorePolicy

    class Spy(real):
        def __init__(self, *a, **k):
            super().__init__(*a, **k)
            seen.append(self)

    monkeypatch.setattr(cs, "ExplorePolicy", Spy)
    task_vector = model.task_vector

    def spy_task_vector(batch):
        encoded.append(batch["ctx_rew"].shape[1])
        return task_vector(batch)

    monkeypatch.setattr(model, "task_vector", spy_task_vector)
    ecfg = loop.replace(cfg.eval, episodes=1, seeds=(0,), csro_context="own", csro_own_steps=80, csro_explore_trajs=2)
    contexts, budget = cs.explore_contexts(model, get_family("point_robot"), [45, 46], ecfg, 0, "cpu")
    assert budget == 7 and [p.start for p in seen] == [0, 20, 40]
    assert encoded == [40, 60]
    zeros = torch.zeros(2, model.encoder.z_dim)
    assert torch.equal(seen[0].z, zeros) and torch.equal(seen[1].z, zeros)
    first_two = [p.transitions() for p in seen[:2]]
    ctx = {k: np.concatenate([t[k] for t in first_two], 1) for k in first_two[0]}
    ctx["ctx_mask"] = np.ones(ctx["ctx_rew"].shape[:2], bool)
    with torch.no_grad():
        z12 = task_vector(to_torch(ctx, CPU))
    assert not torch.allclose(z12, zeros)
    torch.testing.assert_close(seen[2].z, z12)
    assert all(c["ctx_obs"].shape == (60, 2) for c in contexts)
    np.testing.assert_array_equal(contexts[1]["ctx_act"][40:], np.stack(seen[2].actions, 1)[1])


# ------------------------------------------------------------------------------------------------- does it learn


@pytest.mark.parametrize(("variant", "updates"), [("corro", 160), ("csro", 60)])
def test_the_critic_learns_each_tasks_reward_from_its_context(tmp_path, monkeypatch, variant, updates):
    """Does it learn: training tasks that differ only in their reward (+1 on odd tasks, -1 on even ones, the same
    state and action distributions) and γ = 0, so Q's target is the reward (reward scale 1): after the stages and a
    few dozen updates the critic fits it, which only the task vector of each row's own context can tell it (a
    critic blind to the task, or reading another task's vector, stays near the Q loss 2 of the first updates)."""
    eps = point_episodes(range(50), n_eps=3, T=10, seed=3)
    for t, es in eps.items():
        for e in es:
            e.rewards[:] = 1.0 if t % 2 else -1.0
    monkeypatch.setattr(loop, "load_episodes", lambda d, f, q, ts, r=1.0: {int(t): eps[int(t)] for t in ts})
    monkeypatch.setattr(loop, "load_prompts", lambda d, f, ts: {int(t): eps[int(t)] for t in ts})
    monkeypatch.setattr(loop, "check_task_params", lambda *a, **k: None)
    extra = {"corro": ["model.corro.negatives=reward", "model.corro.gamma=0", "model.corro.lr=3e-3",
                       "model.corro.encoder_steps=20"],
             "csro": ["model.csro.gamma=0", "model.csro.reward_scale=1", "model.csro.lr=3e-3"]}[variant]
    cfg = _cfg(tmp_path, variant, *extra)
    learner = get_learner(cfg)
    sampler, info = loop.make_sampler(cfg)
    model = learner.build_model(cfg, info)
    run = tmp_path / "run"
    run.mkdir()
    learner.prepare(cfg, model, sampler, run, CPU, progress=False)
    update = learner.make_update(cfg, model, learner.make_optimizer(model, cfg), CPU)
    q_loss = [float(update(sampler.sample_torch())[0]["q_loss"]) for _ in range(updates)]
    assert np.mean(q_loss[:5]) > 1.0 and np.mean(q_loss[-10:]) < 0.2


@pytest.mark.parametrize("brac", [True, False])
def test_csro_lean_update_gives_the_losses_of_the_step_as_first_written(tmp_path, point_data, brac):
    """The lean update (one actor trunk pass shared by the dual steps and the actor's loss; CLUB's q under
    no_grad) draws the same noise in the same order as the step as first written (``lean=False``), so from one
    model and one torch seed their losses agree to float rounding over several updates."""
    cfg, sampler, model, _ = _setup(tmp_path, "csro", f"model.csro.brac={str(brac).lower()}")
    learner = get_learner(cfg)
    batches = [sampler.sample_torch() for _ in range(3)]
    out = {}
    for lean in (True, False):
        m = copy.deepcopy(model)
        update = learner.make_update(cfg, m, learner.make_optimizer(m, cfg), CPU, lean=lean)
        torch.manual_seed(5)
        out[lean] = [{k: float(v) for k, v in update(b)[0].items()} for b in batches]
    for a, b in zip(out[True], out[False], strict=True):
        assert a.keys() == b.keys()
        for k in a:
            assert a[k] == pytest.approx(b[k], rel=1e-5, abs=1e-6), k


def test_csro_bf16_runs_the_context_networks_in_bf16_and_the_actor_critic_in_float32(tmp_path, point_data):
    """train.amp=bf16: the encoder's and CLUB's matmuls in bf16, the actor's, Q's, V's and the dual critic's in
    float32 (their inputs' dtype, seen by forward hooks on every Linear); the losses stay close to float32's."""
    cfg, sampler, model, _ = _setup(tmp_path, "csro", "train.amp=bf16")
    learner = get_learner(cfg)
    seen = {}

    def hook(name):
        return lambda mod, args, out: seen.setdefault(name, set()).add(out.dtype)

    for name in ("encoder", "club", "actor", "qf", "vf", "dual"):
        for lin in getattr(model, name).modules():
            if isinstance(lin, nn.Linear):
                lin.register_forward_hook(hook(name))
    batch = sampler.sample_torch()
    m32 = copy.deepcopy(model)
    update = learner.make_update(cfg, model, learner.make_optimizer(model, cfg), CPU)
    torch.manual_seed(3)
    parts = update(batch)[0]
    assert seen["encoder"] == {torch.bfloat16} and seen["club"] == {torch.bfloat16}
    assert all(seen[k] == {torch.float32} for k in ("actor", "qf", "vf", "dual"))
    assert all(v.dtype == torch.float32 for v in parts.values())
    cfg32 = loop.replace(cfg, **{"train.amp": "none"})
    u32 = learner.make_update(cfg32, m32, learner.make_optimizer(m32, cfg32), CPU)
    torch.manual_seed(3)
    p32 = u32(batch)[0]
    for k in ("q_loss", "v_loss", "club_loss", "focal_loss"):
        assert float(parts[k]) == pytest.approx(float(p32[k]), rel=0.05, abs=1e-3), k
