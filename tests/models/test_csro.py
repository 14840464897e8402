"""CSRO's representation and BRAC pieces (models/csro.py) against hand-computed values and the reference's
own (N x N, double-loop) formulations, re-written here literally."""

from __future__ import annotations

import math

import pytest
import torch
import torch.nn.functional as F
from torch import nn

from lpdt.methods.context.csro_model import (
    CLUB,
    CSROEncoder,
    DualKLCritic,
    PenaltyWeight,
    actor_loss,
    distance_metric_loss,
    dual_critic_loss,
    dual_divergence,
    gradient_penalty,
    kl_dual_from_logits,
    q_target,
    rlkit_init,
    v_target,
)


def constant_output(net: nn.Module, value: torch.Tensor) -> None:
    """Make an ``mlp`` output ``value`` (pre out-activation) whatever its input: zero weights, last bias = value."""
    linears = [m for m in net.modules() if isinstance(m, nn.Linear)]
    with torch.no_grad():
        for lin in linears:
            lin.weight.zero_()
            lin.bias.zero_()
        linears[-1].bias.copy_(value)


def club_with(mu: float, var: float, x_dim: int = 3, z_dim: int = 2) -> CLUB:
    """A CLUB whose q(z | x) is N(mu, var) per dim for every x (through its own tanh / softplus heads)."""
    club = CLUB(x_dim, z_dim, hidden=(8, 8))
    pre_var = math.log(math.expm1(var))  # softplus^-1
    bias = torch.tensor([math.atanh(mu)] * z_dim + [math.atanh(pre_var)] * z_dim)
    constant_output(club.net, bias)
    return club


# ---------------------------------------------------------------------------------------------- representation


def test_encoder_shapes_and_task_vector():
    torch.manual_seed(0)
    enc = CSROEncoder(obs_dim=4, act_dim=2, hidden=(16, 16), z_dim=5)
    s, a, r = torch.randn(3, 7, 4), torch.randn(3, 7, 2), torch.randn(3, 7, 1)
    z = enc(s, a, r)
    assert z.shape == (3, 7, 5) and z.abs().max() < 1  # tanh output
    assert torch.allclose(enc(s, a, r.squeeze(-1)), z)
    assert CSROEncoder.task_vector(z).shape == (3, 5)
    with_next = CSROEncoder(4, 2, hidden=(16,), z_dim=5, use_next_obs=True)
    assert with_next(s, a, r, s_next=torch.randn(3, 7, 4)).shape == (3, 7, 5)
    with pytest.raises(ValueError):
        with_next(s, a, r)


def test_task_vector_is_masked_mean():
    z = torch.tensor([[[1.0, 2.0], [3.0, 4.0], [5.0, 60.0]], [[0.0, 0.0], [2.0, -2.0], [4.0, 8.0]]])
    assert torch.allclose(CSROEncoder.task_vector(z), torch.tensor([[3.0, 22.0], [2.0, 2.0]]))
    mask = torch.tensor([[True, True, False], [True, False, False]])
    assert torch.allclose(CSROEncoder.task_vector(z, mask), torch.tensor([[2.0, 3.0], [0.0, 0.0]]))


def test_club_gaussian_heads_are_tanh_then_softplus():
    club = CLUB(3, 2, hidden=(8,))
    mu, var = club.gaussian(torch.randn(50, 3) * 100)
    assert mu.shape == var.shape == (50, 2)
    assert mu.abs().max() <= 1 and var.min() > F.softplus(torch.tensor(-1.0)) - 1e-6
    assert var.max() < F.softplus(torch.tensor(1.0)) + 1e-6


def test_club_log_likelihood_and_nll_closed_form():
    club = club_with(mu=0.5, var=0.8)
    x, z = torch.randn(4, 6, 3), torch.randn(4, 6, 2)
    expect = torch.distributions.Normal(0.5, math.sqrt(0.8)).log_prob(z).sum(-1)
    assert torch.allclose(club.log_likelihood(x, z), expect, atol=1e-5)
    # the reference's club_model_loss: mean of (z - mu)^2 / (2 var) + log sqrt(var)
    nll = ((z - 0.5) ** 2 / 1.6 + math.log(math.sqrt(0.8))).mean()
    assert torch.allclose(club.nll_loss(x, z), nll, atol=1e-5)
    assert torch.allclose(club.nll_loss(x, z), -expect.mean() / 2 - 0.5 * math.log(2 * math.pi), atol=1e-5)
    mask = torch.zeros(4, 6, dtype=torch.bool)
    mask[:, :2] = True
    assert torch.allclose(club.nll_loss(x, z, mask), club.nll_loss(x[:, :2], z[:, :2]), atol=1e-6)


def test_club_nll_trains_q_not_z():
    club = CLUB(3, 2, hidden=(8,))
    z = torch.randn(5, 2, requires_grad=True)
    club.nll_loss(torch.randn(5, 3), z.detach()).backward()
    assert all(p.grad is not None for p in club.parameters()) and z.grad is None


def test_club_upper_bound_hand_computed(monkeypatch: pytest.MonkeyPatch):
    club = CLUB(2, 1, hidden=(4,))
    # q(z | x) = N(x[0], x[1]): mu = (0, 1), var = (1, 2); z = (0, 2)
    monkeypatch.setattr(club, "gaussian", lambda x: (x[..., :1], x[..., 1:]))
    x = torch.tensor([[0.0, 1.0], [1.0, 2.0]])
    z = torch.tensor([[0.0], [2.0]])
    # i=1: -(0-0)^2/1 + mean((0-0)^2, (2-0)^2)/1 = 2 ; i=2: -(2-1)^2/2 + mean((0-1)^2, (2-1)^2)/2 = 0
    assert club.upper_bound(x, z).item() == pytest.approx(1.0)


def reference_club_loss(mu: torch.Tensor, var: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
    """The reference's ``position - negative`` (sac.py:316-322), literally: the N x N expansion."""
    t, b, _ = mu.shape
    position = -((z - mu) ** 2 / var).mean()
    mu_e = mu[:, :, None, :].expand(-1, -1, b, -1).reshape(t, b**2, -1)
    var_e = var[:, :, None, :].expand(-1, -1, b, -1).reshape(t, b**2, -1)
    negative = -((z.repeat(1, b, 1) - mu_e) ** 2 / var_e).mean()
    return position - negative


def test_club_upper_bound_matches_reference_and_is_zero_without_x():
    torch.manual_seed(1)
    club = CLUB(3, 4, hidden=(16,))
    x, z = torch.randn(3, 9, 3), torch.randn(3, 9, 4)
    mu, var = club.gaussian(x)
    assert torch.allclose(club.upper_bound(x, z), reference_club_loss(mu, var, z), atol=1e-5)
    mask = torch.ones(3, 9, dtype=torch.bool)
    mask[:, 5:] = False
    assert torch.allclose(club.upper_bound(x, z, mask), reference_club_loss(mu[:, :5], var[:, :5], z[:, :5]),
                          atol=1e-5)
    # q that ignores x: log q(z_i|x_i) - mean_j log q(z_j|x_i) averages to exactly 0
    assert abs(club_with(mu=0.3, var=0.5, x_dim=3, z_dim=4).upper_bound(x, z).item()) < 1e-5


def test_club_upper_bound_trains_z_not_q():
    club = CLUB(3, 2, hidden=(8,))
    z = torch.randn(2, 6, 2, requires_grad=True)
    club.upper_bound(torch.randn(2, 6, 3), z).backward()
    assert z.grad is not None and all(p.grad is None for p in club.parameters())


def reference_focal(z: torch.Tensor, ids: list[int], epsilon: float = 1e-3) -> torch.Tensor:
    """The reference's FOCAL_z_loss double loop (sac.py:226-241), one vector per task (b = 1)."""
    pos, neg, n_pos, n_neg = 0.0, 0.0, 0, 0
    for i in range(len(ids)):
        for j in range(i + 1, len(ids)):
            if ids[i] == ids[j]:
                pos, n_pos = pos + torch.sqrt(torch.mean((z[i] - z[j]) ** 2) + epsilon), n_pos + 1
            else:
                neg, n_neg = neg + 1 / (torch.mean((z[i] - z[j]) ** 2) + epsilon * 100), n_neg + 1
    return pos / (n_pos + epsilon) + neg / (n_neg + epsilon)


def test_distance_metric_loss_hand_computed_and_reference():
    z = torch.tensor([[0.0, 0.0], [1.0, 1.0], [0.0, 2.0]])
    # (0,1) same task, d2 = 1; (0,2) d2 = 2 and (1,2) d2 = 1 different tasks
    expect = math.sqrt(1.001) / 1.001 + (1 / 2.1 + 1 / 1.1) / 2.001
    assert distance_metric_loss(z, torch.tensor([0, 0, 1])).item() == pytest.approx(expect, rel=1e-6)
    torch.manual_seed(2)
    zr, ids = torch.randn(8, 5), [3, 1, 3, 0, 2, 1, 4, 5]
    assert torch.allclose(distance_metric_loss(zr, torch.tensor(ids)), reference_focal(zr, ids), atol=1e-6)
    distinct = list(range(8))  # the reference's meta-batch: no positive pair
    assert torch.allclose(distance_metric_loss(zr, torch.tensor(distinct)), reference_focal(zr, distinct), atol=1e-6)


# ------------------------------------------------------------------------------------------------------- BRAC


def test_kl_dual_known_values():
    c_star = math.log(math.e - 1)  # softplus(c*) = 1: the optimum when pi == beta, value 0
    critic = DualKLCritic(3, 2, hidden=(8,))
    constant_output(critic.net, torch.tensor([c_star]))
    x, a = torch.randn(5, 3), torch.rand(5, 2)
    div = dual_divergence(critic, x, a, a)
    assert div.shape == (5, 1) and div.abs().max() < 1e-6
    for c in (-2.0, 0.0, 0.5, 3.0):  # identical actions: -softplus(c) + log(softplus(c)) + 1 <= 0
        sp = math.log1p(math.exp(c))
        got = kl_dual_from_logits(torch.tensor(c), torch.tensor(c)).item()
        assert got == pytest.approx(-sp + math.log(sp + 1e-8) + 1, abs=1e-6) and got <= 0
    # logits_policy = 1, logits_data = -1
    got = kl_dual_from_logits(torch.tensor(1.0), torch.tensor(-1.0)).item()
    assert got == pytest.approx(-math.log1p(math.exp(-1)) + math.log(math.log1p(math.e)) + 1, abs=1e-6)


def test_dual_critic_loss_constant_critic():
    critic = DualKLCritic(3, 2, hidden=(8,))
    x, a = torch.randn(6, 3), torch.rand(6, 2)
    constant_output(critic.net, torch.tensor([0.0]))  # |c| < 1: no penalty
    loss = dual_critic_loss(critic, x, a, torch.rand(6, 2))
    assert loss.item() == pytest.approx(math.log(2) - math.log(math.log(2) + 1e-8) - 1, abs=1e-6)
    constant_output(critic.net, torch.tensor([2.0]))  # the reference penalises the value: 5 (|c| - 1)^2
    expect = 5.0 * (math.sqrt(4 + 1e-8) - 1) ** 2
    assert gradient_penalty(critic, x, a, torch.rand(6, 2)).item() == pytest.approx(expect)
    assert gradient_penalty(critic, x, a, torch.rand(6, 2), on_gradient=True).item() == 0.0


def test_gradient_penalty_linear_critic():
    critic = DualKLCritic(3, 2)
    critic.net = nn.Linear(5, 1)  # c = w_x . x + w_a . a + b
    with torch.no_grad():
        critic.net.weight.copy_(torch.tensor([[0.5, 0.0, 0.0, 3.0, 4.0]]))
        critic.net.bias.fill_(0.25)
    x, a_data, a_pi = torch.randn(7, 3), torch.rand(7, 2), torch.rand(7, 2)
    # BRAC's penalty: ||dc/da|| = 5 -> 5 * (5 - 1)^2
    assert gradient_penalty(critic, x, a_data, a_pi, on_gradient=True).item() == pytest.approx(80.0, rel=1e-6)
    # the reference's: on the value c(x, a_pi + u (a_data - a_pi)), u ~ U[0, 1] per sample
    gen = torch.Generator().manual_seed(3)
    u = torch.rand(7, 1, generator=torch.Generator().manual_seed(3))
    c = critic(x, a_pi + u * (a_data - a_pi))
    expect = 5.0 * (F.relu(torch.sqrt(1e-8 + c**2) - 1) ** 2).mean()
    assert torch.allclose(gradient_penalty(critic, x, a_data, a_pi, generator=gen), expect)


def test_penalty_weight_dual_step():
    w = PenaltyWeight(init=50.0, max_value=2000.0, target=0.05, lr=1.0)
    a_loss = w.step(torch.tensor([0.1, 0.3]))  # mean 0.2 > target: up by 0.15
    assert w.value.item() == pytest.approx(50.15) and a_loss == pytest.approx(-50.0 * 0.15)
    w.step(torch.tensor([0.0]))  # below: down by 0.05
    assert w.value.item() == pytest.approx(50.10)
    w2 = PenaltyWeight(init=10.0, lr=2.0)
    w2.step(torch.tensor(0.55))
    assert w2.value.item() == pytest.approx(11.0)
    capped = PenaltyWeight(init=1999.9, max_value=2000.0)
    capped.step(torch.tensor(1.05))
    assert capped.raw.item() == pytest.approx(2000.9) and capped.value.item() == 2000.0  # raw not clipped
    floor = PenaltyWeight(init=0.02)
    floor.step(torch.tensor(0.0))
    assert floor.raw.item() == pytest.approx(-0.03) and floor.value.item() == 0.0
    assert "raw" in w.state_dict()


def test_targets_and_actor_loss():
    r, d, v = torch.tensor([[1.0], [2.0]]), torch.tensor([[0.0], [1.0]]), torch.tensor([[10.0], [10.0]])
    assert torch.allclose(q_target(r, d, v, reward_scale=5.0, gamma=0.9), torch.tensor([[14.0], [10.0]]))
    assert torch.allclose(q_target(r, d, v, 5.0, 0.9, penalty=torch.tensor([[1.0], [1.0]])),
                          torch.tensor([[13.1], [10.0]]))
    log_pi, q = torch.tensor([[-1.0], [0.0]]), torch.tensor([[3.0], [5.0]])
    assert torch.allclose(v_target(q, log_pi), torch.tensor([[4.0], [5.0]]))
    div = torch.tensor([[0.1], [0.3]], requires_grad=True)
    alpha = torch.tensor(10.0, requires_grad=True)
    loss = actor_loss(log_pi, q, div, alpha, mean=torch.tensor([[1.0, 3.0]]), log_std=torch.tensor([[-2.0, 0.0]]))
    # mean(-4, -5) + 10 * mean(0.1, 0.3) + 1e-3 * 5 + 1e-3 * 2
    assert loss.item() == pytest.approx(-4.5 + 2.0 + 0.005 + 0.002)
    loss.backward()
    assert alpha.grad is None and div.grad is not None
    assert actor_loss(log_pi, q).item() == pytest.approx(-4.5)


def test_rlkit_init_bounds():
    net = nn.Sequential(nn.Linear(10, 64), nn.ReLU(), nn.Linear(64, 16), nn.ReLU(), nn.Linear(16, 3))
    rlkit_init(net, init_w=3e-3)
    assert net[0].weight.abs().max() <= 1 / 8 and torch.all(net[0].bias == 0.1)
    assert net[2].weight.abs().max() <= 1 / 4 and torch.all(net[2].bias == 0.1)
    assert net[4].weight.abs().max() <= 3e-3 and net[4].bias.abs().max() <= 3e-3
