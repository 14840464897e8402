"""CORRO's representation (models/corro.py) and the shared offline SAC pieces (models/sac.py).

Every loss is checked against a value computed by hand (or by an independent formula) on a tiny input.
"""

from __future__ import annotations

import math

import pytest
import torch
from torch import nn

from lpdt.methods.context.corro_model import (
    AttentionAggregator,
    TransitionCVAE,
    TransitionEncoder,
    context_embedding,
    corro_infonce,
    reward_randomisation_negatives,
)
from lpdt.methods.context.sac import TanhGaussianActor, TwinQ, ValueNet, mlp, sac_losses, soft_update

OBS, ACT = 3, 2


def batch(B: int = 4, seed: int = 0, lead: tuple[int, ...] = ()) -> tuple[torch.Tensor, ...]:
    """Random (s, a, r, s') with leading dims ``(*lead, B)``."""
    g = torch.Generator().manual_seed(seed)
    shape = (*lead, B)
    return (torch.randn(*shape, OBS, generator=g), torch.rand(*shape, ACT, generator=g) * 2 - 1,
            torch.randn(*shape, 1, generator=g), torch.randn(*shape, OBS, generator=g))


def constant_(net: nn.Sequential, value: torch.Tensor | float) -> None:
    """Make an mlp output the constant ``value``: zero weights, last bias = value."""
    with torch.no_grad():
        for m in net:
            if isinstance(m, nn.Linear):
                m.weight.zero_()
                m.bias.zero_()
        net[-1].bias.copy_(torch.as_tensor(value, dtype=net[-1].bias.dtype).expand_as(net[-1].bias))


# ---------------------------------------------------------------- encoder / aggregator


def test_encoder_shapes_unit_norm_and_reads_every_input():
    enc = TransitionEncoder(OBS, ACT, hidden=(16, 16), z_dim=5)
    s, a, r, s2 = batch(B=6, lead=(2,))
    z = enc(s, a, r, s2)
    assert z.shape == (2, 6, 5)
    torch.testing.assert_close(z.norm(dim=-1), torch.ones(2, 6))
    torch.testing.assert_close(enc(s, a, r.squeeze(-1), s2), z)  # [..] rewards accepted
    for i, x in enumerate((s, a, r, s2)):  # the code depends on each of s, a, r, s'
        args = [s, a, r, s2]
        args[i] = x + 1.0
        assert not torch.allclose(enc(*args), z)
    raw = TransitionEncoder(OBS, ACT, hidden=(16,), z_dim=5, normalize=False)
    assert not torch.allclose(raw(s, a, r, s2).norm(dim=-1), torch.ones(2, 6))


def test_aggregator_is_softmax_weighted_sum_and_ignores_masked_rows():
    agg = AttentionAggregator(2)
    with torch.no_grad():
        agg.score.weight.copy_(torch.tensor([[1.0, -2.0]]))
        agg.score.bias.fill_(0.3)
    z = torch.tensor([[[1.0, 0.0], [0.0, 1.0], [2.0, 2.0]]])  # [1, 3, 2]
    s = [1.0 + 0.3, -2.0 + 0.3, 2.0 - 4.0 + 0.3]  # w·z_i + b
    e = [math.exp(v) for v in s]
    w = [v / sum(e) for v in e]
    expected = torch.tensor([[w[0] * 1 + w[2] * 2, w[1] * 1 + w[2] * 2]])
    torch.testing.assert_close(agg(z), expected)

    mask = torch.tensor([[True, True, False]])
    w2 = [e[0] / (e[0] + e[1]), e[1] / (e[0] + e[1])]
    torch.testing.assert_close(agg(z, mask), torch.tensor([[w2[0], w2[1]]]))
    z_junk = z.clone()
    z_junk[0, 2] = torch.tensor([1e4, -1e4])  # a padded row's content must not matter
    torch.testing.assert_close(agg(z_junk, mask), agg(z[:, :2]))
    assert torch.equal(agg(z, torch.zeros(1, 3, dtype=torch.bool)), torch.zeros(1, 2))


def test_context_embedding_freezes_encoder_and_trains_aggregator():
    enc, agg = TransitionEncoder(OBS, ACT, hidden=(8, 8)), AttentionAggregator(5)
    s, a, r, s2 = batch(B=7, lead=(3,))  # [3 tasks, 7 transitions, ...]
    c = context_embedding(enc, agg, s, a, r, s2)
    assert c.shape == (3, 5)
    c.sum().backward()
    assert all(p.grad is None for p in enc.parameters())
    assert agg.score.weight.grad is not None and agg.score.weight.grad.abs().sum() > 0


# ---------------------------------------------------------------- negatives


def test_cvae_sample_shapes_keeps_query_sa_and_varies_with_z():
    torch.manual_seed(0)
    cvae = TransitionCVAE(OBS, ACT, hidden=16, latent=4)
    s, a, _, _ = batch(B=5)
    r_neg, s2_neg = cvae.sample(s, a, 6, generator=torch.Generator().manual_seed(3))
    assert r_neg.shape == (5, 6, 1) and s2_neg.shape == (5, 6, OBS)
    assert not r_neg.requires_grad
    # contract: negative j of query i is decode(s_i, a_i, z_ij), z ~ N(0, I)
    z = torch.randn(5, 6, 4, generator=torch.Generator().manual_seed(3))
    r_ref, s2_ref = cvae.decode(s[:, None].expand(5, 6, OBS), a[:, None].expand(5, 6, ACT), z)
    torch.testing.assert_close(r_neg, r_ref)
    torch.testing.assert_close(s2_neg, s2_ref)
    r_sw, _ = cvae.decode(s[[1, 0, 2, 3, 4], None].expand(5, 6, OBS), a[:, None].expand(5, 6, ACT), z)
    assert not torch.allclose(r_sw[0], r_neg[0])  # another query's s would give other negatives
    assert not torch.allclose(s2_neg[:, 0], s2_neg[:, 1])  # different z, different negatives
    assert not torch.allclose(r_neg[:, 0], r_neg[:, 1])


def test_cvae_loss_equals_hand_formula():
    torch.manual_seed(1)
    cvae = TransitionCVAE(OBS, ACT, hidden=8, latent=3)
    s, a, r, s2 = batch(B=4, seed=2)
    s2_hat, r_hat = torch.tensor([0.5, -1.0, 2.0]), torch.tensor([0.25])
    with torch.no_grad():  # decoder outputs the constant (ŝ', r̂) whatever z is
        cvae.decoder[-1].weight.zero_()
        cvae.decoder[-1].bias.copy_(torch.cat([s2_hat, r_hat]))
    with torch.no_grad():
        mean, logvar = cvae.encode(s, a, r, s2)
    kl = torch.distributions.kl_divergence(torch.distributions.Normal(mean, (0.5 * logvar).exp()),
                                           torch.distributions.Normal(0.0, 1.0)).sum(-1).mean()
    mse_s = ((s2 - s2_hat) ** 2).sum() / (4 * OBS)
    mse_r = ((r - r_hat) ** 2).sum() / 4
    total, parts = cvae.loss(s, a, r, s2, beta=0.2)
    torch.testing.assert_close(total, 0.2 * kl + mse_s + mse_r)
    assert parts["cvae_kl"] == pytest.approx(float(kl), rel=1e-5)
    assert parts["cvae_state_mse"] == pytest.approx(float(mse_s), rel=1e-5)
    assert parts["cvae_reward_mse"] == pytest.approx(float(mse_r), rel=1e-5)

    # the reconstruction goes through z = mean + std * eps (eps from the generator)
    cvae2 = TransitionCVAE(OBS, ACT, hidden=8, latent=3)
    total2, _ = cvae2.loss(s, a, r.squeeze(-1), s2, beta=0.5, generator=torch.Generator().manual_seed(9))
    mean, logvar = cvae2.encode(s, a, r, s2)
    eps = torch.randn(mean.shape, generator=torch.Generator().manual_seed(9))
    r_p, s2_p = cvae2.decode(s, a, mean + (0.5 * logvar).exp() * eps)
    kl2 = (-0.5 * (1 + logvar - mean**2 - logvar.exp())).sum(-1).mean()
    torch.testing.assert_close(total2, 0.5 * kl2 + ((s2_p - s2) ** 2).mean() + ((r_p - r) ** 2).mean())


def test_reward_randomisation_keeps_s2_and_adds_scaled_noise():
    s, a, r, s2 = batch(B=3)
    r_neg, s2_neg = reward_randomisation_negatives(s, a, r, s2, 5, std=0.5, generator=torch.Generator().manual_seed(4))
    assert r_neg.shape == (3, 5, 1) and s2_neg.shape == (3, 5, OBS)
    torch.testing.assert_close(s2_neg, s2[:, None].expand(3, 5, OBS))
    noise = torch.randn(3, 5, 1, generator=torch.Generator().manual_seed(4))
    torch.testing.assert_close(r_neg, r[:, None] + 0.5 * noise)


# ---------------------------------------------------------------- InfoNCE


def test_infonce_equals_hand_cross_entropy():
    th = 0.7
    q = torch.tensor([[1.0, 0.0], [0.0, 1.0]])
    k = torch.tensor([[math.cos(th), math.sin(th)], [0.0, 1.0]])
    neg = torch.tensor([[[0.0, 1.0], [-1.0, 0.0]], [[1.0, 0.0], [0.6, 0.8]]])  # [2, 2, 2]
    tau = 0.1
    logits = [[math.cos(th), 0.0, -1.0], [1.0, 0.0, 0.8]]
    ce = [-(row[0] / tau) + math.log(sum(math.exp(v / tau) for v in row)) for row in logits]
    assert float(corro_infonce(q, k, neg, temperature=tau)) == pytest.approx(sum(ce) / 2, rel=1e-5)
    assert float(corro_infonce(q, k, neg, temperature=1.0)) != pytest.approx(sum(ce) / 2, rel=1e-3)


def test_infonce_near_zero_when_positive_aligned_and_negatives_opposite():
    q = torch.nn.functional.normalize(torch.randn(8, 5, generator=torch.Generator().manual_seed(0)), dim=-1)
    loss = corro_infonce(q, q, -q[:, None].expand(8, 16, 5), temperature=0.1)
    assert float(loss) == pytest.approx(math.log(1 + 16 * math.exp(-20.0)), abs=1e-6)
    assert float(loss) < 1e-6


# ---------------------------------------------------------------- SAC pieces


def test_mlp_twinq_value_shapes():
    net = mlp(4, [8, 8], 3, out_act=nn.Tanh())
    assert [type(m) for m in net] == [nn.Linear, nn.ReLU, nn.Linear, nn.ReLU, nn.Linear, nn.Tanh]
    x, a = torch.randn(5, 4), torch.randn(5, 2)
    q1, q2 = TwinQ(4, 2, [8])(x, a)
    assert q1.shape == q2.shape == (5, 1) and not torch.allclose(q1, q2)
    assert ValueNet(4, [8])(x).shape == (5, 1)


def test_actor_log_prob_matches_change_of_variables_and_bounds():
    low, high = torch.tensor([-2.0, 0.0]), torch.tensor([1.0, 0.5])
    actor = TanhGaussianActor(3, 2, [8], low, high).double()
    m, ls = torch.tensor([0.3, -0.8], dtype=torch.float64), torch.tensor([-0.5, 0.2], dtype=torch.float64)
    with torch.no_grad():
        for lin, b in ((actor.mean, m), (actor.log_std, ls)):
            lin.weight.zero_()
            lin.bias.copy_(b)
    x = torch.randn(6, 3, dtype=torch.float64)
    torch.manual_seed(5)
    act, logp = actor(x)
    assert act.shape == (6, 2) and logp.shape == (6, 1)
    torch.manual_seed(5)
    u = m + ls.exp() * torch.randn(6, 2, dtype=torch.float64)
    scale, center = (high - low).double() / 2, (high + low).double() / 2
    torch.testing.assert_close(act, center + scale * torch.tanh(u))
    # independent: p(a) = N(u; m, s) / |da/du|, the Jacobian by autograd
    u_req = u.clone().requires_grad_(True)
    (center + scale * torch.tanh(u_req)).sum().backward()
    ref = (torch.distributions.Normal(m, ls.exp()).log_prob(u) - u_req.grad.abs().log()).sum(-1, keepdim=True)
    torch.testing.assert_close(logp, ref)
    # deterministic
    torch.testing.assert_close(actor.act(x), (center + scale * torch.tanh(m)).expand(6, 2))
    a_det, lp_det = actor(x, deterministic=True)
    torch.testing.assert_close(a_det, actor.act(x))
    assert torch.isfinite(lp_det).all()
    # bounds, even with a wide Gaussian
    wide = TanhGaussianActor(3, 2, [8], low, high)
    with torch.no_grad():
        wide.log_std.bias.fill_(2.0)
        wide.mean.bias.fill_(3.0)
    a_w, lp_w = wide(torch.randn(2000, 3))
    assert (a_w >= low).all() and (a_w <= high).all() and torch.isfinite(lp_w).all()


def test_soft_update_arithmetic():
    src, tgt = nn.Linear(2, 2), nn.Linear(2, 2)
    with torch.no_grad():
        for p in src.parameters():
            p.fill_(3.0)
        for p in tgt.parameters():
            p.fill_(1.0)
    soft_update(tgt, src, 0.25)
    assert all(torch.allclose(p, torch.full_like(p, 1.5)) for p in tgt.parameters())
    assert all(torch.allclose(p, torch.full_like(p, 3.0)) for p in src.parameters())


def _constant_sac(c: tuple[float, float], d: tuple[float, float], m: float, ls: float):
    """Actor with constant mean/log_std, critic with constant (c1, c2), target critic with constant (d1, d2)."""
    actor = TanhGaussianActor(3, 1, [4], torch.tensor([-1.0]), torch.tensor([1.0]))
    with torch.no_grad():
        for lin, b in ((actor.mean, m), (actor.log_std, ls)):
            lin.weight.zero_()
            lin.bias.fill_(b)
    critic, target = TwinQ(3, 1, [4]), TwinQ(3, 1, [4])
    constant_(critic.q1, c[0])
    constant_(critic.q2, c[1])
    constant_(target.q1, d[0])
    constant_(target.q2, d[1])
    return actor, critic, target


def _log_pi(eps: torch.Tensor, m: float, ls: float) -> torch.Tensor:
    """log π of u = m + e^ls eps for a 1-D tanh-Gaussian on [-1, 1], by hand."""
    u = m + math.exp(ls) * eps
    return -0.5 * eps**2 - ls - 0.5 * math.log(2 * math.pi) - torch.log(1 - torch.tanh(u) ** 2)


def test_sac_losses_constant_networks_equal_hand_td_target():
    c, d, m, ls, gamma, alpha = (1.0, 2.0), (3.0, 0.5), 0.2, -1.0, 0.9, 0.2
    actor, critic, target = _constant_sac(c, d, m, ls)
    B = 4
    x = torch.randn(B, 3, requires_grad=True)
    x2, a = torch.randn(B, 3), torch.rand(B, 1) * 2 - 1
    r, done = torch.tensor([1.0, -1.0, 0.5, 0.0]), torch.tensor([0.0, 1.0, 0.0, 0.0])
    torch.manual_seed(11)
    out = sac_losses(actor, critic, target, x, a, r, x2, done, gamma=gamma, alpha=alpha)
    torch.manual_seed(11)
    eps_target, eps_actor = torch.randn(B, 1), torch.randn(B, 1)  # the two draws, in the function's order
    y = r[:, None] + gamma * (1 - done[:, None]) * (min(d) - alpha * _log_pi(eps_target, m, ls))
    q_loss = ((c[0] - y) ** 2).mean() + ((c[1] - y) ** 2).mean()
    torch.testing.assert_close(out["q_loss"], q_loss)
    torch.testing.assert_close(out["actor_loss"], (alpha * _log_pi(eps_actor, m, ls) - min(c)).mean())
    torch.testing.assert_close(out["q_mean"], torch.tensor(sum(c) / 2))
    assert float(out["cql_loss"]) == 0.0
    assert all(v.dim() == 0 for v in out.values())

    # gradient routing: the critic loss reaches the critic and x, the actor loss only the actor
    out["actor_loss"].backward(retain_graph=True)
    assert all(p.grad is None for p in critic.parameters()) and x.grad is None
    assert actor.mean.bias.grad is not None
    actor.zero_grad(set_to_none=True)
    out["q_loss"].backward()
    assert all(p.grad is None for p in actor.parameters())
    assert critic.q1[-1].bias.grad is not None and x.grad is not None


def test_sac_losses_cql_term_equals_hand_importance_sampled_logsumexp():
    c, d, m, ls, N, w = (1.0, 2.0), (0.0, 0.0), -0.3, -0.7, 3, 2.0
    actor, critic, target = _constant_sac(c, d, m, ls)
    B = 2
    x, x2, a = torch.randn(B, 3), torch.randn(B, 3), torch.zeros(B, 1)
    r = done = torch.zeros(B)
    torch.manual_seed(3)
    out = sac_losses(actor, critic, target, x, a, r, x2, done, cql_weight=w, cql_n_actions=N,
                     generator=torch.Generator().manual_seed(0))
    torch.manual_seed(3)
    _ = torch.randn(B, 1)  # TD-target draw
    log_pi = _log_pi(torch.randn(N * B, 1), m, ls).reshape(N, B)  # policy actions for the CQL estimate
    log_p_unif = -math.log(2.0)  # uniform density on [-1, 1]
    gap = 0.0
    for q in c:  # Q constant: log mean_j exp(q - log p_j) - q
        terms = torch.cat([torch.full((N, B), q - log_p_unif), q - log_pi], dim=0)
        gap += float((torch.logsumexp(terms, 0) - math.log(2 * N) - q).mean())
    assert float(out["cql_loss"]) == pytest.approx(w * gap, rel=1e-5)
    torch.manual_seed(3)  # same TD-target draw
    td = sac_losses(actor, critic, target, x, a, r, x2, done)["q_loss"]
    assert float(out["q_loss"].detach()) == pytest.approx(float(td.detach()) + w * gap, rel=1e-5)
