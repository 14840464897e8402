"""CORRO (Yuan & Lu, ICML 2022): task representations for offline meta-RL by contrastive learning.

CORRO encodes every single transition (s, a, r, s') into a unit vector, trained with InfoNCE so that two
transitions of the *same task* are close and a transition whose (r, s') was produced by *another task at the
same (s, a)* is far: the encoder cannot tell tasks apart by the state-action distribution of the behaviour
policy, only by the reward and dynamics. The negatives' (r, s') come from a CVAE of p(s', r | s, a) trained on
all tasks' data (sampling its prior mixes the tasks), or from reward randomisation (r + noise). A context of
transitions is then pooled by a learned softmax attention, and an offline SAC is trained on ``cat(s, z)``.

Reading order (reference: PKU-RL/CORRO @ 210ad40):

- :class:`TransitionEncoder` — ``models/encoder.py:MLPEncoder``: MLP over ``cat(s, a, r, s')`` (2 ReLU hidden
  layers), L2-normalised output (``--normalize-z`` on);
- :class:`TransitionCVAE` — ``models/generative.py:CVAE``: q(z | s, a, r, s') and p(s', r | s, a, z), one hidden
  layer each, trained alone (``train_generative_model.py``) with ``beta · KL + MSE(s') + MSE(r)``;
  :meth:`TransitionCVAE.sample` draws negatives from the prior at the query's (s, a);
- :func:`reward_randomisation_negatives` — ``train_contrastive.py`` ``relabel_type == 'reward_randomize'``:
  keep (s, a, s'), add N(0, std²) to r;
- :func:`corro_infonce` — ``train_contrastive.py:contrastive_loss``: logits ``[q·k, q·n_1..q·n_N] / tau``,
  cross-entropy with the positive as class 0, mean over the batch;
- :class:`AttentionAggregator` — ``models/encoder.py:SelfAttnEncoder``: ``softmax_N(w·z_i + b)``-weighted sum;
  :func:`context_embedding` — encoder (frozen, as at RL time) + aggregator over a context.

Training (not here): CVAE first; then the encoder alone by InfoNCE (``train_contrastive.py``; query and positive
are two random transitions of one random training task, negatives share the query's (s, a)); then the encoder
is frozen and the aggregator is trained only by the critic's TD loss (``train_offpolicy_with_trained_encoder.py``,
see :func:`lpdt.methods.context.sac.sac_losses`).

Where this departs from the reference, deliberately:

- PyTorch default initialisation (the reference's rlkit ``Mlp``: ``fanin_init`` hidden weights, 0.1 biases,
  U(±3e-3) last layer);
- every module accepts any leading dimensions (``[..., dim]``), rewards as ``[..., 1]`` or ``[...]``;
- :class:`AttentionAggregator` takes an optional padding mask (the reference always pools a full trajectory);
- random draws (CVAE prior and reparameterisation, reward noise) take an optional ``torch.Generator``.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from lpdt.methods.context.sac import mlp


def _reward(r: torch.Tensor, s: torch.Tensor) -> torch.Tensor:
    """Reward ``[...]`` or ``[..., 1]`` -> ``[..., 1]`` (``s [..., obs]`` gives the rank), in ``s``'s dtype."""
    r = r.to(s.dtype)
    return r.unsqueeze(-1) if r.dim() == s.dim() - 1 else r


class TransitionEncoder(nn.Module):
    """One transition -> a task vector: ``z = normalize(MLP(cat(s, a, r, s')))`` ``[..., z_dim]``.

    ``standardise=True`` (``model.corro.inputs=standardised``, not the reference's): ``cat(s, a, r, s')`` is
    standardised per dimension by the buffers ``input_mean``, ``input_std`` ``[2·obs + act + 1]`` first (set by
    :meth:`set_input_scale`; identity until then).
    """

    def __init__(
        self, obs_dim: int, act_dim: int, hidden: Sequence[int] = (64, 64), z_dim: int = 5, normalize: bool = True,
        standardise: bool = False,
    ) -> None:
        super().__init__()
        self.z_dim = int(z_dim)
        self.normalize = bool(normalize)
        in_dim = 2 * obs_dim + act_dim + 1
        self.net = mlp(in_dim, hidden, self.z_dim)
        self.standardise = bool(standardise)
        if self.standardise:  # only then, so checkpoints made before the option load as they are
            self.register_buffer("input_mean", torch.zeros(in_dim))  # [in]
            self.register_buffer("input_std", torch.ones(in_dim))  # [in]

    @torch.no_grad()
    def set_input_scale(self, mean: torch.Tensor, std: torch.Tensor) -> None:
        """``input_mean``, ``input_std`` ``[2·obs + act + 1]`` (per column of ``cat(s, a, r, s')``); a std under
        1e-6 counts as 1 (a constant input, e.g. Cheetah's torso y, stays 0 after its mean is taken off)."""
        std = std.to(self.input_std)
        self.input_mean.copy_(mean.to(self.input_mean))
        self.input_std.copy_(torch.where(std < 1e-6, torch.ones_like(std), std))

    def forward(self, s: torch.Tensor, a: torch.Tensor, r: torch.Tensor, s2: torch.Tensor) -> torch.Tensor:
        """``s, s2 [..., obs]``, ``a [..., act]``, ``r [..., 1]`` (or ``[...]``) -> ``z [..., z_dim]``, unit L2 norm."""
        x = torch.cat([s, a, _reward(r, s), s2], dim=-1)
        if self.standardise:
            x = (x - self.input_mean) / self.input_std
        z = self.net(x)
        return F.normalize(z, dim=-1) if self.normalize else z


class AttentionAggregator(nn.Module):
    """Context pooling: ``c = Σ_i softmax_i(w·z_i + b) z_i`` over the (unmasked) transitions."""

    def __init__(self, z_dim: int) -> None:
        super().__init__()
        self.score = nn.Linear(int(z_dim), 1)

    def forward(self, z: torch.Tensor, mask: torch.Tensor | None = None) -> torch.Tensor:
        """``z [B, N, z]``, ``mask [B, N]`` (True = real transition, False = padding) -> ``[B, z]``.

        Masked transitions get zero weight; a row with no real transition pools to zeros.
        """
        scores = self.score(z).squeeze(-1)  # [B, N]
        if mask is None:
            return (torch.softmax(scores, dim=-1).unsqueeze(-1) * z).sum(-2)
        mask = mask.to(device=z.device, dtype=torch.bool)
        scores = scores.masked_fill(~mask, torch.finfo(scores.dtype).min)
        weights = torch.softmax(scores, dim=-1) * mask  # all-masked rows: uniform * 0 = 0
        return (weights.unsqueeze(-1) * z).sum(-2)


class TransitionCVAE(nn.Module):
    """CVAE of ``(s', r)`` given ``(s, a)``: encoder q(z | s, a, r, s'), decoder p(s', r | s, a, z), prior N(0, I).

    Reference sizes (``relabel_model_config``): ``hidden=64, latent=5`` (Point-robot, Cheetah-vel),
    ``hidden=128, latent=64`` (Ant-dir, Hopper/Walker-param); one hidden layer.
    """

    def __init__(self, obs_dim: int, act_dim: int, hidden: int = 64, latent: int = 5, layers: int = 1) -> None:
        super().__init__()
        self.obs_dim, self.latent = int(obs_dim), int(latent)
        hid = [int(hidden)] * int(layers)
        self.encoder = mlp(2 * obs_dim + act_dim + 1, hid, 2 * self.latent)  # -> (mean, logvar)
        self.decoder = mlp(obs_dim + act_dim + self.latent, hid, obs_dim + 1)  # -> (s', r)

    def encode(
        self, s: torch.Tensor, a: torch.Tensor, r: torch.Tensor, s2: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``(s, a, r, s')`` -> posterior ``mean [..., latent]``, ``logvar [..., latent]``."""
        out = self.encoder(torch.cat([s, a, _reward(r, s), s2], dim=-1))
        return out[..., : self.latent], out[..., self.latent :]

    def decode(self, s: torch.Tensor, a: torch.Tensor, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``s [..., obs]``, ``a [..., act]``, ``z [..., latent]`` -> ``r̂ [..., 1]``, ``ŝ' [..., obs]``."""
        out = self.decoder(torch.cat([s, a, z], dim=-1))
        return out[..., self.obs_dim :], out[..., : self.obs_dim]

    def loss(
        self,
        s: torch.Tensor,
        a: torch.Tensor,
        r: torch.Tensor,
        s2: torch.Tensor,
        beta: float = 0.2,
        generator: torch.Generator | None = None,
    ) -> tuple[torch.Tensor, dict[str, float]]:
        """``beta · KL + MSE(ŝ', s') + MSE(r̂, r)`` on a batch ``[B, ...]``, and its parts.

        ``KL = mean_B Σ_latent -½(1 + logvar - mean² - exp(logvar))``; both MSEs average over all elements
        (``F.mse_loss``: ``[B, obs]`` and ``[B, 1]``); ``z = mean + exp(logvar/2) · eps``, ``eps`` from ``generator``.
        """
        r = _reward(r, s)
        mean, logvar = self.encode(s, a, r, s2)
        eps = torch.randn(mean.shape, generator=generator, dtype=mean.dtype, device=mean.device)
        r_hat, s2_hat = self.decode(s, a, mean + (0.5 * logvar).exp() * eps)
        kl = (-0.5 * (1 + logvar - mean.pow(2) - logvar.exp())).sum(-1).mean()
        state_mse = F.mse_loss(s2_hat, s2)
        reward_mse = F.mse_loss(r_hat, r)
        total = beta * kl + state_mse + reward_mse
        return total, {"cvae_loss": float(total.detach()), "cvae_kl": float(kl.detach()),
                       "cvae_state_mse": float(state_mse.detach()), "cvae_reward_mse": float(reward_mse.detach())}

    @torch.no_grad()
    def sample(
        self, s: torch.Tensor, a: torch.Tensor, n: int, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """``n`` negatives per query from the prior, at the query's own (s, a): ``s [B, obs]``, ``a [B, act]`` ->
        ``r_neg [B, n, 1]``, ``s2_neg [B, n, obs]`` (decoder means, ``z ~ N(0, I)`` from ``generator``; no grad).
        """
        z = torch.randn((*s.shape[:-1], int(n), self.latent), generator=generator, dtype=s.dtype, device=s.device)
        s_rep = s.unsqueeze(-2).expand(*s.shape[:-1], int(n), s.shape[-1])
        a_rep = a.unsqueeze(-2).expand(*a.shape[:-1], int(n), a.shape[-1])
        return self.decode(s_rep, a_rep, z)


def reward_randomisation_negatives(
    s: torch.Tensor,
    a: torch.Tensor,
    r: torch.Tensor,
    s2: torch.Tensor,
    n: int,
    std: float = 0.5,
    generator: torch.Generator | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` negatives per query that keep its (s, a, s') and perturb its reward: ``r + N(0, std²)``.

    ``s [B, obs]`` and ``a [B, act]`` are the negatives' (s, a) unchanged (kept in the signature for symmetry
    with :meth:`TransitionCVAE.sample`); returns ``r_neg [B, n, 1]``, ``s2_neg [B, n, obs]`` (a copy of s').
    """
    del a
    r = _reward(r, s)
    r_rep = r.unsqueeze(-2).expand(*r.shape[:-1], int(n), 1)
    noise = torch.randn(r_rep.shape, generator=generator, dtype=r.dtype, device=r.device)
    s2_neg = s2.unsqueeze(-2).expand(*s2.shape[:-1], int(n), s2.shape[-1]).clone()
    return r_rep + float(std) * noise, s2_neg


def corro_infonce(
    query: torch.Tensor, positive: torch.Tensor, negatives: torch.Tensor, temperature: float = 0.1
) -> torch.Tensor:
    """InfoNCE: ``query [B, z]``, ``positive [B, z]``, ``negatives [B, n, z]`` -> 0-d loss.

    ``logits = [q·k, q·n_1, ..., q·n_n] / temperature`` (plain dot products: the encoder's outputs are unit
    vectors, so these are cosines), cross-entropy with class 0, averaged over the batch.
    """
    pos = (query * positive).sum(-1, keepdim=True)  # [B, 1]
    neg = torch.einsum("bd,bnd->bn", query, negatives)  # [B, n]
    logits = torch.cat([pos, neg], dim=-1) / float(temperature)
    labels = torch.zeros(logits.shape[0], dtype=torch.long, device=logits.device)
    return F.cross_entropy(logits, labels)


def context_embedding(
    encoder: TransitionEncoder,
    aggregator: AttentionAggregator,
    s: torch.Tensor,
    a: torch.Tensor,
    r: torch.Tensor,
    s2: torch.Tensor,
    mask: torch.Tensor | None = None,
    freeze_encoder: bool = True,
) -> torch.Tensor:
    """Task vector of a context: ``s, s2 [B, N, obs]``, ``a [B, N, act]``, ``r [B, N, 1]`` -> ``[B, z_dim]``.

    The per-transition codes are computed without gradient when ``freeze_encoder`` (CORRO's RL stage); the
    aggregator keeps its graph, so a loss on the result trains it.
    """
    with torch.set_grad_enabled(torch.is_grad_enabled() and not freeze_encoder):
        z = encoder(s, a, r, s2)  # [B, N, z]
    return aggregator(z, mask)
