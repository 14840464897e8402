"""Offline actor-critic pieces shared by the context-based meta-RL baselines (CORRO, CSRO).

SAC with a fixed entropy coefficient, as CORRO's ``algorithms/sac.py`` runs it (PKU-RL/CORRO: the
``update_critic`` / ``update_actor`` pair, ``automatic_entropy_tuning`` off), with CQL as an optional term:

- :func:`mlp` — Linear+activation stack;
- :class:`TanhGaussianActor` — π(a|x): a Gaussian in pre-tanh space, squashed by tanh and rescaled to the
  action box ``[low, high]``; ``log_prob`` is the density of the *returned* action (tanh and rescale
  Jacobians included);
- :class:`TwinQ` / :class:`ValueNet` — two Q heads Q(x, a) / a state value V(x);
- :func:`soft_update` — Polyak averaging of target parameters;
- :func:`sac_losses` — twin-Q TD loss (+ optional CQL) and the actor loss for one batch.

The input ``x`` of every network is whatever the method builds (CORRO: ``cat(state, task vector)``).

Where this departs from the reference:

- PyTorch's default initialisation everywhere (rlkit's ``fanin_init``, 0.1 biases and U(±3e-3) / U(±1e-3)
  last layers are not reproduced);
- the tanh correction is the exact ``2 (log 2 - u - softplus(-2u))`` instead of ``log(1 - tanh(u)^2 + 1e-6)``,
  and the actor rescales to the action box itself (the reference's policy emits [-1, 1] and its env wrapper
  rescales), so ``log_prob`` carries ``-sum(log((high - low) / 2))``; with ``low=-1, high=1`` it is the
  reference's quantity;
- the actor loss is computed in the same call as the critic loss, i.e. against the critic *before* this step's
  update (the reference steps the critics first); the actor loss gives no gradient to the critic, the critic
  loss none to the actor, so one ``backward`` on their sum is safe;
- CQL (off by default, never used by CORRO): the reference's ``estimate_log_sum_exp_q`` averages Q/p, not
  exp(Q)/p, and weights only the log-sum-exp term; here the importance-sampled log-sum-exp is computed in log
  space and the weight multiplies the whole gap (CQL(H), Kumar et al. 2020).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn
from torch.func import functional_call

LOG_2PI = math.log(2.0 * math.pi)


def mlp(
    in_dim: int,
    hidden: Sequence[int],
    out_dim: int,
    act: type[nn.Module] = nn.ReLU,
    out_act: nn.Module | None = None,
) -> nn.Sequential:
    """``Linear(in, h1), act, ..., Linear(h_k, out)`` (+ ``out_act``): ``[..., in_dim] -> [..., out_dim]``."""
    layers: list[nn.Module] = []
    d = int(in_dim)
    for h in hidden:
        layers += [nn.Linear(d, int(h)), act()]
        d = int(h)
    layers.append(nn.Linear(d, int(out_dim)))
    if out_act is not None:
        layers.append(out_act)
    return nn.Sequential(*layers)


def _as_bound(value: torch.Tensor | float, act_dim: int) -> torch.Tensor:
    """An action bound as a float tensor ``[act_dim]`` (scalars broadcast)."""
    return torch.as_tensor(value, dtype=torch.float32).detach().clone().reshape(-1).expand(act_dim).clone()


class TanhGaussianActor(nn.Module):
    """π(a|x): ``u ~ N(mean(x), std(x))``, ``a = center + scale · tanh(u)`` with ``center, scale`` of ``[low, high]``.

    ``log_std`` is clamped to ``[log_std_min, log_std_max]`` (the reference's -20 and 2).
    """

    def __init__(
        self,
        in_dim: int,
        act_dim: int,
        hidden: Sequence[int],
        action_low: torch.Tensor,
        action_high: torch.Tensor,
        log_std_min: float = -20.0,
        log_std_max: float = 2.0,
    ) -> None:
        super().__init__()
        hidden = [int(h) for h in hidden]
        self.act_dim = int(act_dim)
        self.trunk = mlp(in_dim, hidden[:-1], hidden[-1], out_act=nn.ReLU()) if hidden else nn.Identity()
        last = hidden[-1] if hidden else int(in_dim)
        self.mean = nn.Linear(last, self.act_dim)
        self.log_std = nn.Linear(last, self.act_dim)
        self.log_std_min, self.log_std_max = float(log_std_min), float(log_std_max)
        low, high = _as_bound(action_low, self.act_dim), _as_bound(action_high, self.act_dim)
        if not bool((high > low).all()):
            raise ValueError(f"action_high must exceed action_low, got {low.tolist()} / {high.tolist()}")
        self.register_buffer("low", low)  # [act]
        self.register_buffer("high", high)  # [act]

    @property
    def scale(self) -> torch.Tensor:
        """``(high - low) / 2`` ``[act]``."""
        return (self.high - self.low) / 2

    @property
    def center(self) -> torch.Tensor:
        """``(high + low) / 2`` ``[act]``."""
        return (self.high + self.low) / 2

    def params(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``x [..., in]`` -> pre-tanh ``mean [..., act]`` and clamped ``log_std [..., act]``."""
        h = self.trunk(x)
        log_std = self.log_std(h).clamp(self.log_std_min, self.log_std_max)
        return self.mean(h), log_std

    def forward(self, x: torch.Tensor, deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """``x [..., in]`` -> ``action [..., act]`` (rsample, or tanh(mean) if deterministic), ``log_prob [..., 1]``.

        ``log_prob = Σ_i [log N(u_i; mean_i, std_i) - log(1 - tanh(u_i)^2) - log scale_i]``.
        """
        return self.sample(*self.params(x), deterministic=deterministic)

    def sample(self, mean: torch.Tensor, log_std: torch.Tensor,
               deterministic: bool = False) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`forward` from given :meth:`params` (one trunk pass shared by several draws): ``action [..., act]``,
        ``log_prob [..., 1]``; each call draws its own noise (``torch.randn_like``)."""
        eps = torch.zeros_like(mean) if deterministic else torch.randn_like(mean)
        u = mean + log_std.exp() * eps  # [..., act]: the reparameterised pre-tanh sample
        log_normal = -0.5 * eps.pow(2) - log_std - 0.5 * LOG_2PI  # log N(u; mean, std), per dim
        log_det_tanh = 2.0 * (math.log(2.0) - u - F.softplus(-2.0 * u))  # log(1 - tanh(u)^2), exact
        log_prob = (log_normal - log_det_tanh - self.scale.log()).sum(-1, keepdim=True)  # [..., 1]
        return self.center + self.scale * torch.tanh(u), log_prob

    def act(self, x: torch.Tensor) -> torch.Tensor:
        """Deterministic action ``center + scale · tanh(mean(x))`` ``[..., act]`` (evaluation)."""
        mean, _ = self.params(x)
        return self.center + self.scale * torch.tanh(mean)


class TwinQ(nn.Module):
    """Two independent Q heads over ``cat(x, a)``."""

    def __init__(self, in_dim: int, act_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.q1 = mlp(in_dim + act_dim, hidden, 1)
        self.q2 = mlp(in_dim + act_dim, hidden, 1)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``x [..., in]``, ``a [..., act]`` -> ``q1 [..., 1]``, ``q2 [..., 1]``."""
        xa = torch.cat([x, a], dim=-1)
        return self.q1(xa), self.q2(xa)


class ValueNet(nn.Module):
    """State value V(x)."""

    def __init__(self, in_dim: int, hidden: Sequence[int]) -> None:
        super().__init__()
        self.v = mlp(in_dim, hidden, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``x [..., in]`` -> ``v [..., 1]``."""
        return self.v(x)


@torch.no_grad()
def soft_update(target: nn.Module, source: nn.Module, tau: float) -> None:
    """In place, for every parameter pair: ``target <- (1 - tau) · target + tau · source`` (buffers untouched)."""
    for t, s in zip(target.parameters(), source.parameters(), strict=True):
        t.lerp_(s, float(tau))


def _column(v: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    """Reward / done ``[B]`` or ``[B, 1]`` -> ``[B, 1]`` in ``ref``'s dtype."""
    v = v.to(ref.dtype)
    return v.unsqueeze(-1) if v.dim() == ref.dim() - 1 else v


def _cql_gap(
    critic: TwinQ,
    actor: TanhGaussianActor,
    x: torch.Tensor,
    q1: torch.Tensor,
    q2: torch.Tensor,
    n_actions: int,
    generator: torch.Generator | None,
) -> torch.Tensor:
    """CQL(H) gap ``Σ_heads mean_B[log ∫ exp Q(x, a) da - Q(x, a_data)]`` (importance-sampled log-sum-exp).

    ``log ∫ exp Q ≈ log(1/(2N) Σ_j exp(Q(x, a_j) - log p(a_j)))`` over N uniform actions in the box and N
    policy actions (sampled without gradient, as in the reference), both with their densities.
    """
    B, N = x.shape[0], int(n_actions)
    x_rep = x.unsqueeze(0).expand(N, *x.shape).reshape(N * B, -1)  # [N*B, in]
    low, high = actor.low.to(x.dtype), actor.high.to(x.dtype)
    u = torch.rand((N * B, actor.act_dim), generator=generator, dtype=x.dtype, device=x.device)
    a_unif = low + (high - low) * u  # [N*B, act]
    log_p_unif = -(high - low).log().sum()  # uniform density over the box
    with torch.no_grad():
        a_pi, log_p_pi = actor(x_rep.detach())  # [N*B, act], [N*B, 1]
    qu1, qu2 = critic(x_rep, a_unif)  # [N*B, 1] each
    qp1, qp2 = critic(x_rep, a_pi)
    gap = x.new_zeros(())
    for qu, qp, q_data in ((qu1, qp1, q1), (qu2, qp2, q2)):
        terms = torch.cat([(qu - log_p_unif).reshape(N, B), (qp - log_p_pi).reshape(N, B)], dim=0)  # [2N, B]
        lse = torch.logsumexp(terms, dim=0) - math.log(2 * N)  # [B]
        gap = gap + (lse - q_data.reshape(B)).mean()
    return gap


def sac_losses(
    actor: TanhGaussianActor,
    critic: TwinQ,
    target_critic: TwinQ,
    x: torch.Tensor,
    a: torch.Tensor,
    r: torch.Tensor,
    x2: torch.Tensor,
    done: torch.Tensor,
    *,
    gamma: float = 0.99,
    alpha: float = 0.2,
    cql_weight: float = 0.0,
    cql_n_actions: int = 10,
    generator: torch.Generator | None = None,
) -> dict[str, torch.Tensor]:
    """SAC losses (fixed entropy coefficient) for one batch of built inputs.

    Shapes: ``x, x2 [B, in]`` (e.g. ``cat(s, z)``, ``cat(s', z)``), ``a [B, act]``, ``r, done [B]`` or ``[B, 1]``.

    - TD target (no gradient): ``y = r + gamma (1 - done) (min_i Q̄_i(x2, a2) - alpha log π(a2|x2))``,
      ``a2 ~ π(·|x2)``, Q̄ = ``target_critic``;
    - ``q_loss = MSE(Q_1(x, a), y) + MSE(Q_2(x, a), y)`` (+ ``cql_weight`` · CQL gap, see :func:`_cql_gap`,
      ``cql_n_actions`` uniform and policy actions, uniform draws from ``generator``); gradients reach the
      critic and, through ``x``, whatever built it (CORRO trains its aggregator this way), never the actor;
    - ``actor_loss = mean(alpha log π(ã|x) - min_i Q_i(x, ã))``, ``ã ~ π(·|x.detach())``; gradients reach the
      actor only (the critic is read with detached parameters).

    Returns 0-d tensors: ``q_loss``, ``actor_loss``, ``q_mean`` (mean of (Q_1+Q_2)/2 on the data, detached),
    ``cql_loss`` (the weighted CQL term, 0 when off, detached), ``log_pi`` (mean log π(ã|x), detached).
    """
    r, done = _column(r, x), _column(done, x)
    with torch.no_grad():
        a2, log_p2 = actor(x2)
        t1, t2 = target_critic(x2, a2)
        y = r + gamma * (1.0 - done) * (torch.min(t1, t2) - alpha * log_p2)  # [B, 1]
    q1, q2 = critic(x, a)
    q_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
    cql = x.new_zeros(())
    if cql_weight > 0:
        cql = cql_weight * _cql_gap(critic, actor, x, q1, q2, cql_n_actions, generator)
        q_loss = q_loss + cql

    x_d = x.detach()
    a_new, log_p = actor(x_d)
    frozen = {k: v.detach() for k, v in critic.named_parameters()}
    frozen.update(dict(critic.named_buffers()))
    n1, n2 = functional_call(critic, frozen, (x_d, a_new))
    actor_loss = (alpha * log_p - torch.min(n1, n2)).mean()
    return {
        "q_loss": q_loss,
        "actor_loss": actor_loss,
        "q_mean": ((q1 + q2) / 2).mean().detach(),
        "cql_loss": cql.detach(),
        "log_pi": log_p.mean().detach(),
    }
