"""CSRO (Gao et al., NeurIPS 2023, "Context Shift Reduction for Offline Meta-RL") inside lpdt: its pieces.

CSRO is PEARL/FOCAL-style offline meta-RL: a deterministic context encoder turns each transition of a
task's context into an embedding, the task vector z is their mean, and a BRAC actor-critic (SAC with a
learned KL penalty towards the behaviour data) is conditioned on z. Its own contribution is a *max-min
mutual-information* representation objective — the encoder minimises a CLUB upper bound on I(z; (s, a))
(so z carries the task, not the behaviour policy that chose the actions) while a variational net q(z | s, a)
is fitted to keep the bound tight — plus FOCAL's distance-metric loss between the task vectors of different
tasks; and, at test time, a "non-prior" context collection (random actions first; see the report of the
training loop). Reference: MoreanP/CSRO @ 7db1efd (``rlkit/torch/sac/sac.py`` ``_take_step``,
``rlkit/torch/brac/divergences.py``, ``launch_experiment.py``, ``configs/*.json`` over ``configs/default.py``).

Reading order (one training step, in the reference's order):

- :class:`CSROEncoder` — per-transition embedding ``tanh(MLP(s, a, r[, s']))`` (deterministic; s' only where
  the config sets ``use_next_obs_in_context``: walker, hopper); :meth:`CSROEncoder.task_vector` = the mean
  over the context's transitions (the reference's ``infer_posterior``: ``z_means = mean(params, dim=1)``);
- :class:`DualKLCritic` + :func:`dual_critic_loss` — the BRAC dual critic, ``c_iter = 3`` Adam steps per
  training step, on (s, a_data, a_policy.detach(), z.detach());
- :func:`dual_divergence` — the per-sample dual KL estimate D(pi || beta) the actor pays for;
- :class:`CLUB` — q(z | s, a): :meth:`CLUB.nll_loss` fits it to the *detached* embeddings, then
  :meth:`CLUB.upper_bound` (q detached) is the encoder's loss, with :func:`distance_metric_loss` (FOCAL);
- :func:`q_target` / :func:`v_target` / :func:`actor_loss` — the SAC/BRAC targets and the actor's loss;
- :class:`PenaltyWeight` — BRAC's penalty weight alpha, a dual step towards the target divergence 0.05.

Deliberate differences from the reference (the math is the reference's unless listed):

- networks are built with ``lpdt.methods.context.sac.mlp`` (PyTorch's default init); :func:`rlkit_init` re-creates
  rlkit's init (hidden weights U(+-1/sqrt(out_features)) — rlkit's ``fanin_init`` reads ``size[0]`` —,
  hidden biases 0.1, last layer U(+-init_w)) for whoever wants it;
- :meth:`CLUB.upper_bound` computes the reference's all-pairs term ``mean_j (z_j - mu_i)^2`` through the
  identity ``(mu_i - zbar)^2 + mean_j (z_j - zbar)^2`` instead of materialising the N x N expansion (same
  value, O(N) memory); it, and the other losses, take an optional mask the reference does not have;
- :func:`distance_metric_loss` is the reference's ``FOCAL_z_loss`` double loop, vectorised (same value);
- :func:`gradient_penalty` reproduces the reference, which — unlike BRAC — never takes a gradient: it
  penalises the critic's *value* at the interpolated action, ``5 * mean(relu(sqrt(1e-8 + c^2) - 1)^2)``;
  ``on_gradient=True`` gives BRAC's real penalty on ``||d c / d a||`` instead (not the default);
- :class:`PenaltyWeight` writes the reference's autograd step on ``-mean(alpha * (div - target))`` as the
  closed-form ``alpha += lr * (mean(div) - target)``; as in the reference the stored value is never
  clipped, only the value used (``[0, alpha_max]``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from lpdt.methods.context.sac import mlp

KL_EPS = 1e-8
"""BRAC's ``EPS`` inside ``log(softplus(c) + EPS)`` and the slope's ``sqrt(EPS + .)``."""


def rlkit_init(net: nn.Module, init_w: float = 3e-3, hidden_bias: float = 0.1) -> nn.Module:
    """rlkit's ``Mlp`` init on an ``mlp``: hidden Linears U(+-1/sqrt(out_features)), bias ``hidden_bias``;
    the last Linear U(+-init_w) (weights and bias). The reference: 3e-3 for Q/V/critic/encoder/CLUB, 1e-3
    for the policy's mean and log-std heads."""
    linears = [m for m in net.modules() if isinstance(m, nn.Linear)]
    with torch.no_grad():
        for lin in linears[:-1]:
            bound = 1.0 / math.sqrt(lin.weight.shape[0])  # rlkit's fanin_init uses size[0] = out_features
            lin.weight.uniform_(-bound, bound)
            lin.bias.fill_(hidden_bias)
        linears[-1].weight.uniform_(-init_w, init_w)
        linears[-1].bias.uniform_(-init_w, init_w)
    return net


def _masked_mean(x: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """Mean of ``x`` (any shape), over the entries where ``mask`` (broadcastable to ``x``) is true."""
    if mask is None:
        return x.mean()
    w = mask.to(x.dtype).expand_as(x)
    return (x * w).sum() / w.sum().clamp_min(1.0)


# --------------------------------------------------------------------------------------------- representation


class CSROEncoder(nn.Module):
    """Context encoder: one transition (s, a, r[, s']) -> an embedding in (-1, 1)^z (MLP, ReLU, tanh out).

    The reference (``launch_experiment.py``: ``MlpEncoder(hidden_sizes=[200, 200, 200], output_activation=
    torch.tanh)``, input ``cat(o, a, r[, o'])``) is deterministic: no information bottleneck
    (``use_information_bottleneck=False``), no product of Gaussians; the task vector is a plain mean.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: Sequence[int] = (200, 200, 200), z_dim: int = 20,
                 use_next_obs: bool = False) -> None:
        super().__init__()
        self.z_dim, self.use_next_obs = z_dim, use_next_obs
        in_dim = obs_dim + act_dim + 1 + (obs_dim if use_next_obs else 0)
        self.net = mlp(in_dim, hidden, z_dim, out_act=nn.Tanh())

    def forward(self, s: torch.Tensor, a: torch.Tensor, r: torch.Tensor,
                s_next: torch.Tensor | None = None) -> torch.Tensor:
        """``s [..., obs]``, ``a [..., act]``, ``r [..., 1]`` or ``[...]``[, ``s_next [..., obs]``] -> ``[..., z]``."""
        if r.dim() == s.dim() - 1:
            r = r.unsqueeze(-1)
        parts = [s, a, r]
        if self.use_next_obs:
            if s_next is None:
                raise ValueError("this encoder reads s' (use_next_obs=True): pass s_next")
            parts.append(s_next)
        return self.net(torch.cat(parts, dim=-1))

    @staticmethod
    def task_vector(z: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """Per-transition embeddings ``z [B, N, z]`` (``mask [B, N]``, true = real) -> the task vector ``[B, z]``:
        their (masked) mean over the N context transitions."""
        if mask is None:
            return z.mean(dim=-2)
        w = mask.to(z.dtype).unsqueeze(-1)  # [B, N, 1]
        return (z * w).sum(dim=-2) / w.sum(dim=-2).clamp_min(1.0)


class CLUB(nn.Module):
    """CLUB's variational net q(z | x), x = (s, a): a diagonal Gaussian, mean ``mu`` and variance ``var``.

    As the reference (``club_model = MlpEncoder(..., output_size=2 * latent, output_activation=torch.tanh)``,
    ``sac.py:300-302``): the tanh is applied to *both* halves of the output, then ``var = softplus(.)``, so
    ``mu`` lies in (-1, 1) and ``var`` in (softplus(-1), softplus(1)) = (0.313, 1.313). x is (s, a) in every
    config the reference ships (``context[..., :club_input_dim]``).
    """

    def __init__(self, x_dim: int, z_dim: int, hidden: Sequence[int] = (200, 200, 200)) -> None:
        super().__init__()
        self.z_dim = z_dim
        self.net = mlp(x_dim, hidden, 2 * z_dim, out_act=nn.Tanh())

    def gaussian(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``x [..., x_dim]`` -> ``(mu, var)``, each ``[..., z]``."""
        out = self.net(x)
        return out[..., : self.z_dim], F.softplus(out[..., self.z_dim:])

    def log_likelihood(self, x: torch.Tensor, z: torch.Tensor) -> torch.Tensor:
        """The full log density ``log q(z | x)`` ``[...]`` (summed over the z dims, constants included)."""
        mu, var = self.gaussian(x)
        return -0.5 * ((z - mu) ** 2 / var + var.log() + math.log(2 * math.pi)).sum(dim=-1)

    def nll_loss(self, x: torch.Tensor, z: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """What fits q (the reference's ``club_model_loss`` before its weight, 10 in every config):
        ``mean over transitions and dims of [(z - mu)^2 / (2 var) + log sqrt(var)]`` — the Gaussian NLL per
        dimension without its ``0.5 log 2 pi``. Pass ``z`` detached (the reference does)."""
        mu, var = self.gaussian(x)
        per = (z - mu) ** 2 / (2 * var) + 0.5 * var.log()  # [..., N, z]
        return _masked_mean(per, None if mask is None else mask.unsqueeze(-1))

    def upper_bound(self, x: torch.Tensor, z: torch.Tensor, mask: torch.Tensor | None = None,
                    detach_q: bool = True) -> torch.Tensor:
        """The encoder's CLUB loss (before its weight): the reference's ``position - negative`` (``sac.py:311-322``).

        ``x [..., N, x_dim]``, ``z [..., N, z]`` (N transitions of one task's context; pairs never cross the
        leading dims), ``mask [..., N]``. With ``ell(z | x) = -(z - mu(x))^2 / var(x)`` per dim (the log density
        times 2, its log-variance and constant dropped — they cancel in the difference):
        ``mean over i, dims of [ell(z_i | x_i) - mean_j ell(z_j | x_i)]``, j over all N (i included). This is
        CLUB's estimate ``mean_i [log q(z_i|x_i) - mean_j log q(z_j|x_i)]`` times 2 / z_dim (the reference averages
        over dims where CLUB's code sums and halves). ``detach_q``: q is a fixed critic here (the reference
        detaches its output); gradients reach ``z`` only.
        """
        if detach_q:
            with torch.no_grad():  # q is a fixed critic here: no graph through it
                mu, var = self.gaussian(x)
        else:
            mu, var = self.gaussian(x)
        if mask is None:
            zbar = z.mean(dim=-2, keepdim=True)  # [..., 1, z]
            spread = ((z - zbar) ** 2).mean(dim=-2, keepdim=True)  # mean_j (z_j - zbar)^2
        else:
            w = mask.to(z.dtype).unsqueeze(-1)  # [..., N, 1]
            n = w.sum(dim=-2, keepdim=True).clamp_min(1.0)
            zbar = (z * w).sum(dim=-2, keepdim=True) / n
            spread = (((z - zbar) ** 2) * w).sum(dim=-2, keepdim=True) / n
        positive = -((z - mu) ** 2) / var  # ell(z_i | x_i)            [..., N, z]
        negative = -((mu - zbar) ** 2 + spread) / var  # mean_j ell(z_j | x_i)  [..., N, z]
        return _masked_mean(positive - negative, None if mask is None else mask.unsqueeze(-1))


def distance_metric_loss(z: torch.Tensor, task_ids: torch.Tensor, epsilon: float = 1e-3) -> torch.Tensor:
    """FOCAL's distance-metric loss on task vectors, as CSRO computes it (``sac.py:226-241`` ``FOCAL_z_loss``).

    ``z [B, z]``: one task vector per meta-batch entry (the mean over that entry's context — the reference
    indexes ``task_z[i * b]``), ``task_ids [B]``. Over the pairs i < j, with ``d2 = mean over dims of
    (z_i - z_j)^2``: same task -> ``sqrt(d2 + epsilon)``, different tasks -> ``1 / (d2 + 100 epsilon)``;
    returns ``sum_pos / (n_pos + epsilon) + sum_neg / (n_neg + epsilon)`` (the epsilon in the denominators is the
    reference's). The reference's meta-batch has distinct tasks (``replace=False``), so its positive term is 0.
    Weighted by ``z_loss_weight`` = 10 there.
    """
    i, j = torch.triu_indices(z.shape[0], z.shape[0], offset=1, device=z.device)
    d2 = ((z[i] - z[j]) ** 2).mean(dim=-1)  # [P]
    same = task_ids[i] == task_ids[j]
    pos = torch.where(same, torch.sqrt(d2 + epsilon), torch.zeros_like(d2)).sum()
    neg = torch.where(same, torch.zeros_like(d2), 1.0 / (d2 + 100 * epsilon)).sum()
    n_pos = same.sum().to(z.dtype)
    return pos / (n_pos + epsilon) + neg / ((~same).sum().to(z.dtype) + epsilon)


# ------------------------------------------------------------------------------------------------------- BRAC


class DualKLCritic(nn.Module):
    """BRAC's dual-form divergence critic c(x, a) -> a logit ``[B, 1]``; x = cat(s, z) (the reference feeds
    ``(obs, action, task_z.detach())``; 3 x 256 ReLU layers, Adam lr 1e-4)."""

    def __init__(self, in_dim: int, act_dim: int, hidden: Sequence[int] = (256, 256, 256)) -> None:
        super().__init__()
        self.net = mlp(in_dim + act_dim, hidden, 1)

    def forward(self, x: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        """``x [B, in_dim]``, ``a [B, act]`` -> ``[B, 1]``."""
        return self.net(torch.cat([x, a], dim=-1))


def kl_dual_from_logits(logits_policy: torch.Tensor, logits_data: torch.Tensor) -> torch.Tensor:
    """BRAC's KL dual: ``-softplus(c(s, a_data)) + log(softplus(c(s, a_pi)) + 1e-8) + 1`` (elementwise).

    The Fenchel dual of KL(pi || beta) with f = log softplus(c) + 1: E_pi[f] - E_beta[exp(f - 1)]; maximised
    over c it estimates KL(pi || beta). For a_pi == a_data it is <= 0, equal to 0 where softplus(c) = 1."""
    return -F.softplus(logits_data) + torch.log(F.softplus(logits_policy) + KL_EPS) + 1.0


def dual_divergence(critic: DualKLCritic, x: torch.Tensor, a_data: torch.Tensor,
                    a_policy: torch.Tensor) -> torch.Tensor:
    """Per-sample dual KL estimate ``[B, 1]``: what the critic maximises (its mean) and what the actor pays
    (``alpha * div``, gradient through ``a_policy``). The reference: ``dual_estimate(obs, new_actions, actions,
    task_z.detach())`` (``sac.py:286``), computed after the critic's steps."""
    return kl_dual_from_logits(critic(x, a_policy), critic(x, a_data))


def gradient_penalty(critic: DualKLCritic, x: torch.Tensor, a_data: torch.Tensor, a_policy: torch.Tensor,
                     weight: float = 5.0, on_gradient: bool = False,
                     generator: torch.Generator | None = None) -> torch.Tensor:
    """The dual critic's penalty at ``a = a_pi + u (a_data - a_pi)``, ``u ~ U[0, 1]`` per sample.

    Default (the reference's ``gradient_penalty.forward``): ``slope = sqrt(1e-8 + sum c(x, a)^2)`` — the critic's
    *value*, no gradient is taken —, ``weight * mean(relu(slope - 1)^2)``. ``on_gradient=True``: BRAC's
    penalty, the slope being ``||d c / d a||``.
    """
    u = torch.rand(x.shape[0], 1, device=x.device, dtype=x.dtype, generator=generator)
    a = a_policy + u * (a_data - a_policy)
    if on_gradient:
        a = a.detach().requires_grad_(True)
        c = critic(x, a)
        g = torch.autograd.grad(c.sum(), a, create_graph=True)[0]
        slope = torch.sqrt(KL_EPS + (g**2).sum(dim=-1))
    else:
        slope = torch.sqrt(KL_EPS + (critic(x, a) ** 2).sum(dim=-1))
    return weight * F.relu(slope - 1.0).pow(2).mean()


def dual_critic_loss(critic: DualKLCritic, x: torch.Tensor, a_data: torch.Tensor, a_policy: torch.Tensor,
                     penalty_weight: float = 5.0, on_gradient: bool = False,
                     generator: torch.Generator | None = None) -> torch.Tensor:
    """The critic's loss: ``-mean(dual_divergence) + gradient_penalty``. Pass ``x`` (with z) and ``a_policy``
    detached, as the reference does; it takes ``c_iter = 3`` such steps per training step."""
    div = dual_divergence(critic, x, a_data, a_policy)
    return -div.mean() + gradient_penalty(critic, x, a_data, a_policy, penalty_weight, on_gradient, generator)


class PenaltyWeight(nn.Module):
    """BRAC's learned penalty weight alpha (the reference's ``_alpha_var`` / ``get_alpha``).

    ``value`` = ``clamp(raw, 0, max_value)`` (what the actor uses); :meth:`step` is one dual step on
    ``-mean(alpha * (div - target))`` with SGD lr ``lr``: ``raw += lr * (mean(div) - target)``. The raw value is
    not clipped (as the reference). Reference values: init 50 (cheetah-vel, walker, hopper) / 500 (ant-goal,
    humanoid-dir), max 2000 (cheetah, ant-goal, humanoid) / 1e4 (walker, hopper), target 0.05, lr 1.
    """

    raw: torch.Tensor

    def __init__(self, init: float = 500.0, max_value: float = 2000.0, target: float = 0.05,
                 lr: float = 1.0) -> None:
        super().__init__()
        self.max_value, self.target, self.lr = float(max_value), float(target), float(lr)
        self.register_buffer("raw", torch.tensor(float(init)))

    @property
    def value(self) -> torch.Tensor:
        """The weight the actor's loss uses (a 0-d tensor, no gradient): ``clamp(raw, 0, max_value)``."""
        return self.raw.clamp(0.0, self.max_value)

    @torch.no_grad()
    def step(self, div: torch.Tensor) -> float:
        """One dual step from the divergence estimates ``div`` (any shape; detached): up when
        ``mean(div) > target``, down when below. Returns the reference's ``a_loss`` (before the step)."""
        gap = float(div.detach().mean()) - self.target
        a_loss = -float(self.raw) * gap
        self.raw += self.lr * gap
        return a_loss


# ----------------------------------------------------------------------------------------- SAC / BRAC targets


def q_target(rewards: torch.Tensor, terminals: torch.Tensor, next_v: torch.Tensor, reward_scale: float,
             gamma: float, penalty: torch.Tensor | None = None) -> torch.Tensor:
    """``r * reward_scale + (1 - d) * gamma * (V_target(s', z) - penalty)`` ``[B, 1]`` (no gradient wanted).

    The reference sets ``use_value_penalty=False`` everywhere: ``penalty`` (``alpha * div``) stays None."""
    v = next_v if penalty is None else next_v - penalty
    return rewards * reward_scale + (1.0 - terminals) * gamma * v


def v_target(min_q_new: torch.Tensor, log_pi: torch.Tensor, max_entropy: bool = True) -> torch.Tensor:
    """V's regression target ``min(Q1, Q2)(s, a_pi, z) - log pi(a_pi | s, z)`` (temperature 1: the reward scale
    plays the entropy weight), detached."""
    return (min_q_new - log_pi if max_entropy else min_q_new).detach()


def actor_loss(log_pi: torch.Tensor, min_q_new: torch.Tensor, div: torch.Tensor | None = None,
               alpha: torch.Tensor | float = 0.0, mean: torch.Tensor | None = None,
               log_std: torch.Tensor | None = None, mean_reg: float = 1e-3, std_reg: float = 1e-3) -> torch.Tensor:
    """``mean(log_pi - minQ(s, a_pi) + alpha * div)`` (``div`` None = plain SAC, point-robot's ``use_brac=0``)
    ``+ mean_reg * mean(mu^2) + std_reg * mean(log_std^2)`` (the pre-tanh Gaussian's, where given).
    ``alpha`` is used detached (the reference's ``get_alpha.detach()``)."""
    per = log_pi - min_q_new
    if div is not None:
        a = alpha.detach() if isinstance(alpha, torch.Tensor) else alpha
        per = per + a * div
    loss = per.mean()
    if mean is not None:
        loss = loss + mean_reg * (mean**2).mean()
    if log_std is not None:
        loss = loss + std_reg * (log_std**2).mean()
    return loss
