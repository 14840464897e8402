"""CORRO (Yuan & Lu, ICML 2022) as an lpdt learner: ``model.variant=corro``, options ``model.corro.*``.

The whole method, in the order a run trains it (reference: PKU-RL/CORRO at 210ad40; the pieces are in
``corro_model.py`` and ``sac.py``, the shared data, policy and learner skeleton in ``common.py``):

1. stage ``cvae`` (``negatives=generative`` only): a conditional VAE of (s', r) given (s, a) on every
   training task's transitions, β·KL + MSE(s') + MSE(r), then frozen;
2. stage ``encoder``: the transition encoder (s, a, r, s') -> unit z, by InfoNCE over dot products / τ: the
   query and its positive are two independent transitions of one random training task; its 16 negatives keep
   the query's (s, a) and take (s', r) from the CVAE with z ~ N(0, I) (or, ``negatives=reward``, its
   reward plus N(0, 0.5²)); then frozen;
3. the main stage (``train.steps`` updates): SAC with twin Q and fixed α on ``cat(s, z_task)``; z_task is the
   attention aggregate of the frozen encoder's codes of one whole random episode of the task (the context);
   the aggregator trains through the critics' TD loss only, the actor sees the inputs detached. With
   ``model.corro.codes=standardised`` the codes are standardised first, by statistics of the training tasks'
   mean codes fixed after stage 2.

Test time: the context is one random episode of the test task's prompt set (the few-shot information every
lpdt method gets), encoded once; deterministic actions.

Deliberate differences from the reference (docs/fidelity.md, "CORRO"): the CVAE trains on the training
tasks only (the reference's trains on all 40 tasks, test tasks included); stage sizes are ``model.corro.*``
steps (the reference: CVAE 100 epochs — it loads epoch 5 —, encoder 200k steps, RL 200k); every update draws
its own meta-batch of tasks (the reference keeps one set of 16 for 200 updates); the actor's loss is taken
against the critics before this update's step; PyTorch's default initialisation; raw (unnormalised)
states, as the reference; and, as options (off by default), standardised codes (``codes=standardised``) and
standardised encoder inputs (``inputs=standardised``).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from lpdt.config import Config
from lpdt.learners.base import Update
from lpdt.learners.stage import run_stage
from lpdt.methods.context.common import (
    ContextLearner,
    TransitionTable,
    expand_task,
    to_torch,
)
from lpdt.methods.context.config import corro_caveats
from lpdt.methods.context.corro_model import (
    AttentionAggregator,
    TransitionCVAE,
    TransitionEncoder,
    corro_infonce,
    reward_randomisation_negatives,
)
from lpdt.methods.context.sac import TanhGaussianActor, TwinQ, sac_losses, soft_update
from lpdt.runs import read_metrics

NegativesFn = Callable[[dict[str, torch.Tensor], np.ndarray, int, torch.Generator],
                      tuple[torch.Tensor, torch.Tensor]]
"""``(query, task, n, generator) -> (r_neg [B, n, 1], s2_neg [B, n, obs])``: a contrastive batch's negatives."""


class CORRO(nn.Module):
    """Every network of a CORRO run (one module: one checkpoint)."""

    def __init__(self, c: Any, obs_dim: int, act_dim: int, action_low: torch.Tensor, action_high: torch.Tensor) -> None:
        super().__init__()
        self.cfg = c
        self.encoder = TransitionEncoder(obs_dim, act_dim, c.encoder_hidden, c.z_dim,
                                         standardise=c.inputs == "standardised")
        self.aggregator = AttentionAggregator(c.z_dim)
        self.cvae = TransitionCVAE(obs_dim, act_dim, c.cvae_hidden, c.cvae_latent) if c.negatives == "generative" \
            else None
        self.actor = TanhGaussianActor(obs_dim + c.z_dim, act_dim, c.hidden, action_low, action_high)
        self.critic = TwinQ(obs_dim + c.z_dim, act_dim, c.hidden)
        self.target_critic = TwinQ(obs_dim + c.z_dim, act_dim, c.hidden)
        self.target_critic.load_state_dict(self.critic.state_dict())
        self.target_critic.requires_grad_(False)
        if c.codes == "standardised":  # set by the learner after the encoder stage; saved with the model
            self.register_buffer("code_mean", torch.zeros(c.z_dim))  # [z]
            self.register_buffer("code_std", torch.ones(c.z_dim))  # [z]

    def task_vector(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Contexts ``ctx_* [T, N, ...]`` -> task vectors ``[T, z]``: frozen codes, trainable attention."""
        with torch.no_grad():
            z = self.encoder(batch["ctx_obs"], batch["ctx_act"], batch["ctx_rew"], batch["ctx_next_obs"])  # [T, N, z]
            if self.cfg.codes == "standardised":
                z = (z - self.code_mean) / self.code_std
        return self.aggregator(z, batch["ctx_mask"])

    @torch.no_grad()
    def task_mean_codes(self, table: TransitionTable, device: torch.device) -> torch.Tensor:
        """Each task of ``table``'s mean code, all of its transitions through the encoder (unit codes, before any
        standardisation): ``[n_tasks, z]``."""
        means = []
        for d in table.data:
            b = to_torch({k: d[k] for k in ("obs", "act", "rew", "next_obs")}, device)
            means.append(self.encoder(b["obs"], b["act"], b["rew"], b["next_obs"]).mean(0))  # [z]
        return torch.stack(means)

    @torch.no_grad()
    def set_code_scale(self, table: TransitionTable, device: torch.device) -> None:
        """``code_mean``, ``code_std`` ``[z]``: the mean and the std over the training tasks of
        :meth:`task_mean_codes`; a std under 1e-6 counts as 1e-6."""
        m = self.task_mean_codes(table, device)  # [n_tasks, z]
        self.code_mean.copy_(m.mean(0))
        self.code_std.copy_(m.std(0, unbiased=False).clamp_min(1e-6))

    def parts(self) -> dict[str, nn.Module]:
        """The trained parts, for the parameter counts."""
        out: dict[str, nn.Module] = {"encoder": self.encoder, "aggregator": self.aggregator, "actor": self.actor,
                                     "critics": self.critic}
        if self.cvae is not None:
            out["cvae"] = self.cvae
        return out


def transition_scale(table: TransitionTable) -> tuple[np.ndarray, np.ndarray]:
    """The per-column mean and population std ``[2·obs + act + 1]`` of ``cat(s, a, r, s')`` over every training
    transition of ``table`` (float64 sums task by task: no copy of the whole table)."""
    n, total, sq = 0, 0.0, 0.0
    for d in table.data:
        x = np.concatenate([d[k].reshape(len(d["rew"]), -1) for k in ("obs", "act", "rew", "next_obs")], 1)
        x = x.astype(np.float64)
        n, total, sq = n + len(x), total + x.sum(0), sq + np.square(x).sum(0)
    mean = total / n
    return mean, np.sqrt(np.maximum(sq / n - np.square(mean), 0.0))


def contrastive_step(model: CORRO, table: TransitionTable, c: Any, rng: np.random.Generator,
                     device: torch.device, negatives_fn: NegativesFn | None = None) -> torch.Tensor:
    """One contrastive batch's loss: ``encoder_batch_size`` queries, each with a positive of its task and
    ``negatives_n`` negatives at its own (s, a).

    ``negatives_fn(query, task, n, generator) -> (r_neg [B, n, 1], s2_neg [B, n, obs])`` replaces the configured
    negatives (``query``: the batch's tensors, ``task [B]``: each query's task index in ``table``); None (every
    run) takes ``c.negatives``. ``benchmarks/corro_negatives.py`` uses it to train the same step on other
    negatives."""
    n_tasks = len(table.tasks)
    task = rng.integers(n_tasks, size=c.encoder_batch_size)
    q = {k: [] for k in ("obs", "act", "rew", "next_obs")}
    p = {k: [] for k in q}
    for i in task:  # query and positive: independent uniform transitions of one task
        a, b = table.draw(int(i), 1, rng), table.draw(int(i), 1, rng)
        for k in q:
            q[k].append(a[k][0])
            p[k].append(b[k][0])
    qt = to_torch({k: np.stack(v) for k, v in q.items()}, device)
    pt = to_torch({k: np.stack(v) for k, v in p.items()}, device)
    gen = torch.Generator(device=device).manual_seed(int(rng.integers(2**62)))
    if negatives_fn is not None:
        r_neg, s2_neg = negatives_fn(qt, task, c.negatives_n, gen)
    elif c.negatives == "generative":
        r_neg, s2_neg = model.cvae.sample(qt["obs"], qt["act"], c.negatives_n, generator=gen)  # [B, n, 1], [B, n, obs]
    else:
        r_neg, s2_neg = reward_randomisation_negatives(qt["obs"], qt["act"], qt["rew"], qt["next_obs"], c.negatives_n,
                                                       std=c.reward_std, generator=gen)
    n = c.negatives_n
    s_rep = qt["obs"].unsqueeze(1).expand(-1, n, -1)
    a_rep = qt["act"].unsqueeze(1).expand(-1, n, -1)
    enc = model.encoder
    z_q = enc(qt["obs"], qt["act"], qt["rew"], qt["next_obs"])  # [B, z]
    z_p = enc(pt["obs"], pt["act"], pt["rew"], pt["next_obs"])  # [B, z]
    z_n = enc(s_rep, a_rep, r_neg, s2_neg)  # [B, n, z]
    return corro_infonce(z_q, z_p, z_n, c.temperature)


class CORROLearner(ContextLearner):
    """CORRO: contrastive transition encoder, attention aggregate, SAC (see the module docstring)."""

    variant = "corro"
    section = "corro"
    model_cls = CORRO
    context = "episode"

    def prepare(self, cfg: Config, model: nn.Module, sampler: Any, run_dir: Path, device: torch.device,
                progress: bool = True) -> None:
        """Stage ``cvae`` (generative negatives), then stage ``encoder``; both frozen after."""
        c, t = cfg.model.corro, cfg.train
        table: TransitionTable = sampler.table
        if model.encoder.standardise:  # from the data alone: a resume sets the same values
            model.encoder.set_input_scale(*(torch.from_numpy(x) for x in transition_scale(table)))
        if model.cvae is not None:
            cvae = model.cvae
            opt = torch.optim.Adam(cvae.parameters(), lr=c.cvae_lr)

            def cvae_step(rng: np.random.Generator) -> dict[str, float]:
                b = to_torch(table.pooled(c.cvae_batch_size, rng), device)
                gen = torch.Generator(device=device).manual_seed(int(rng.integers(2**62)))
                loss, parts = cvae.loss(b["obs"], b["act"], b["rew"], b["next_obs"], c.cvae_beta, generator=gen)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                return parts

            run_stage("cvae", run_dir, cvae, opt, c.cvae_steps, cvae_step, t.seed, t.ckpt_every, c.stage_log_every,
                      device, progress)
        enc_opt = torch.optim.Adam(model.encoder.parameters(), lr=c.encoder_lr)

        def encoder_step(rng: np.random.Generator) -> dict[str, float]:
            loss = contrastive_step(model, table, c, rng, device)
            enc_opt.zero_grad(set_to_none=True)
            loss.backward()
            enc_opt.step()
            return {"contrastive_loss": float(loss.detach())}

        run_stage("encoder", run_dir, model.encoder, enc_opt, c.encoder_steps, encoder_step, t.seed, t.ckpt_every,
                  c.stage_log_every, device, progress)
        for caveat in corro_caveats(cfg, read_metrics(Path(run_dir) / "metrics.jsonl")):
            print(f"warning: {run_dir}: {caveat}", file=sys.stderr, flush=True)
        if c.codes == "standardised":
            model.set_code_scale(table, device)

    def make_optimizer(self, model: nn.Module, cfg: Config) -> torch.optim.Optimizer:
        """One Adam over the actor, the critics and the aggregator (all at ``model.corro.lr``)."""
        lr = cfg.model.corro.lr
        groups = [{"params": list(m.parameters()), "lr": lr, "name": name}
                  for name, m in (("actor", model.actor), ("critic", model.critic), ("aggregator", model.aggregator))]
        return torch.optim.Adam(groups, lr=lr)

    def make_update(self, cfg: Config, model: nn.Module, optimizer: torch.optim.Optimizer,
                    device: torch.device) -> Update:
        c = cfg.model.corro

        def update(batch: dict[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], None]:
            T, B = batch["obs"].shape[:2]
            zt = expand_task(model.task_vector(batch), B)  # [T, B, z]
            x = torch.cat([batch["obs"], zt], -1).reshape(T * B, -1)
            x2 = torch.cat([batch["next_obs"], zt], -1).reshape(T * B, -1)
            out = sac_losses(model.actor, model.critic, model.target_critic, x, batch["act"].reshape(T * B, -1),
                             batch["rew"].reshape(T * B, 1), x2, batch["done"].reshape(T * B, 1), gamma=c.gamma,
                             alpha=c.alpha, cql_weight=c.cql_weight)
            loss = out["q_loss"] + out["actor_loss"]  # disjoint gradients (sac.py)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            soft_update(model.target_critic, model.critic, c.tau)
            parts = {"loss": loss.detach(), "q_loss": out["q_loss"].detach(), "actor_loss": out["actor_loss"].detach(),
                     "q_mean": out["q_mean"], "log_pi": out["log_pi"]}
            if c.cql_weight > 0:
                parts["cql_loss"] = out["cql_loss"]
            return parts, None

        return update

    # ------------------------------------------------------------------ evaluation