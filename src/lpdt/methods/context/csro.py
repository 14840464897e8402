"""CSRO (Gao et al., NeurIPS 2023) as an lpdt learner: ``model.variant=csro``, options ``model.csro.*``.

The whole method (reference: MoreanP/CSRO at 7db1efd, ``rlkit/torch/sac/sac.py``; the pieces are in
``csro_model.py`` and ``sac.py``, the shared data, policy and learner skeleton in ``common.py``). One update,
on ``meta_batch`` distinct training tasks, each with ``batch_size`` transitions and a context of
``context_batch`` uniform transitions of its own data:

1. z_i = encoder(s, a, r) per context transition, the task vector z = their mean; every network below reads
   ``cat(s, z.detach())`` (no gradient from the RL losses into the encoder);
2. BRAC's dual-KL critic: ``dual_steps`` steps on ``-mean(dual divergence) + value penalty`` (fresh policy
   actions each step); then the divergence of the policy's actions, with its gradient into the actor;
3. CLUB: q(z | s, a) fitted by its negative log-likelihood on the detached codes (``club_fit_weight``);
4. the encoder: ``club_weight`` · CLUB upper bound (the mutual information between a transition's code and
   its (s, a): what the behaviour policy leaves in the context) + ``focal_weight`` · FOCAL's distance metric
   on the task vectors (its only gradients);
5. twin Q on ``reward_scale · r + γ (1 − d) V̄(s', z)``; V on ``min Q(s, ã) − log π(ã)`` with the updated Qs,
   V̄ by Polyak averaging; the actor on ``log π − min Q + α · divergence`` (``brac=false``: without the
   divergence, Point-robot's plain SAC) plus 1e-3 on the Gaussian's mean² and log-std²;
6. α's dual step toward the target divergence (capped at ``penalty_max``).

Each step is taken by one Adam over all the parts (the dual critic at ``dual_lr``): each loss's gradient goes
only to its own part (``backward(inputs=...)``), and Adam skips the parts without a gradient.

Test time, two protocols, reported apart (never in one table cell): the few-shot protocol every lpdt method
gets (``eval.csro_context=demos``: the context is one random episode of the test task's prompt set, the task
vector its mean code, deterministic actions), and CSRO's own (``eval.csro_context=own``, :func:`explore_contexts`:
random-action then policy exploration in the test task, the task vector from what it explored, the last
evaluation episode's return; eval file ``<checkpoint>_own.json`` with its online budget).

Deliberate differences (docs/fidelity.md, "CSRO"): the dual critic's ``dual_steps`` steps reuse this update's
batch with fresh policy actions (the reference draws a fresh RL batch for the second and third); PyTorch's
default initialisation; the actor's log-std clamped to [-20, 0] as the reference (``policies.py``).
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from lpdt.config import Config, EvalConfig
from lpdt.data.arrays import to_torch
from lpdt.envs.rollout import run_batched
from lpdt.errors import ConfigError
from lpdt.learners.base import TestPrompts, Update
from lpdt.methods.context.common import ActionMap, ContextLearner, expand_task
from lpdt.methods.context.csro_model import (
    CLUB,
    CSROEncoder,
    DualKLCritic,
    PenaltyWeight,
    actor_loss,
    distance_metric_loss,
    dual_critic_loss,
    dual_divergence,
    q_target,
    v_target,
)
from lpdt.methods.context.sac import TanhGaussianActor, TwinQ, ValueNet, soft_update
from lpdt.utils import bf16_autocast

if TYPE_CHECKING:
    from lpdt.data.arrays import StateNorm
    from lpdt.data.storage import Episode
    from lpdt.envs.base import TaskFamily
    from lpdt.envs.rollout import Policy
    from lpdt.runs import RunInfo


class CSRO(nn.Module):
    """Every network of a CSRO run (one module: one checkpoint)."""

    def __init__(self, c: Any, obs_dim: int, act_dim: int, action_low: torch.Tensor, action_high: torch.Tensor) -> None:
        super().__init__()
        x_dim = obs_dim + c.z_dim
        self.encoder = CSROEncoder(obs_dim, act_dim, c.encoder_hidden, c.z_dim)
        self.club = CLUB(obs_dim + act_dim, c.z_dim, c.club_hidden)
        self.actor = TanhGaussianActor(x_dim, act_dim, c.hidden, action_low, action_high, log_std_max=0.0)
        self.qf = TwinQ(x_dim, act_dim, c.hidden)
        self.vf = ValueNet(x_dim, c.hidden)
        self.vf_target = ValueNet(x_dim, c.hidden)
        self.vf_target.load_state_dict(self.vf.state_dict())
        self.vf_target.requires_grad_(False)
        self.dual = DualKLCritic(x_dim, act_dim, c.hidden)
        self.penalty = PenaltyWeight(c.penalty_init, c.penalty_max, c.penalty_target, c.penalty_lr)

    def codes(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Per-transition codes of the contexts ``[T, N, z]``."""
        return self.encoder(batch["ctx_obs"], batch["ctx_act"], batch["ctx_rew"])

    def task_vector(self, batch: Mapping[str, torch.Tensor]) -> torch.Tensor:
        """Contexts ``ctx_* [T, N, ...]`` -> task vectors ``[T, z]``: the masked mean code."""
        return CSROEncoder.task_vector(self.codes(batch), batch["ctx_mask"])

    def parts(self) -> dict[str, nn.Module]:
        """The trained parts, for the optimiser's groups and the parameter counts."""
        return {"encoder": self.encoder, "club": self.club, "actor": self.actor, "qf": self.qf, "vf": self.vf,
                "dual": self.dual}


def _step(optimizer: torch.optim.Optimizer, loss: torch.Tensor, part: nn.Module) -> None:
    """One Adam step of ``part`` alone on ``loss`` (the gradient goes to its parameters only)."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward(inputs=list(part.parameters()))
    optimizer.step()


def context_amp(cfg: Config, device: torch.device) -> Callable[[], Any]:
    """A context-manager factory: :func:`lpdt.utils.bf16_autocast` (the rule every learner's step follows), else
    a no-op."""
    if bf16_autocast(cfg.train.amp, device.type) is not None:
        return lambda: bf16_autocast(cfg.train.amp, device.type)
    return contextlib.nullcontext


class CSROLearner(ContextLearner):
    """CSRO: CLUB + FOCAL task encoder, BRAC (see the module docstring)."""

    variant = "csro"
    section = "csro"
    model_cls = CSRO
    context = "uniform"

    def make_optimizer(self, model: nn.Module, cfg: Config) -> torch.optim.Optimizer:
        c = cfg.model.csro
        groups = [{"params": list(m.parameters()), "lr": c.dual_lr if name == "dual" else c.lr, "name": name}
                  for name, m in model.parts().items()]
        return torch.optim.Adam(groups, lr=c.lr)

    def make_update(self, cfg: Config, model: nn.Module, optimizer: torch.optim.Optimizer,
                    device: torch.device, lean: bool = True) -> Update:
        """One CSRO update (module docstring). ``lean`` (the default) runs the actor's trunk once per update:
        its ``(mean, log_std)`` on ``cat(s, z)`` serve the dual steps' policy actions (detached, fresh noise
        each step, drawn in the same order) and the actor's own loss, since the actor does not change before
        its step at the end. ``lean=False`` is the step as first written — a no-grad actor pass per dual step
        and two more for the actor's loss — kept for ``benchmarks/csro_update.py``'s before / after and its
        test: the same losses, up to float rounding.

        Precision: where the run's ``train.amp`` is bf16 (``fast`` on a CPU with avx512_bf16, :func:`context_amp`),
        the context networks — the encoder and CLUB, over ``meta_batch x context_batch`` rows, most of the
        update's matmuls on Point-robot — run under bf16 autocast, their outputs (tanh-bounded) back in float32;
        the actor-critic stays float32 (a bf16 output would quantise Q, ~-1,000 on Point-robot at reward scale
        100, to steps of 4)."""
        c = cfg.model.csro
        amp = context_amp(cfg, device)

        def update(batch: dict[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], None]:
            T, B = batch["obs"].shape[:2]
            with amp():
                codes = model.codes(batch).float()  # [T, N, z]
            z = CSROEncoder.task_vector(codes, batch["ctx_mask"])  # [T, z]
            zt = expand_task(z.detach(), B)  # [T, B, z]
            x = torch.cat([batch["obs"], zt], -1).reshape(T * B, -1)
            x2 = torch.cat([batch["next_obs"], zt], -1).reshape(T * B, -1)
            a = batch["act"].reshape(T * B, -1)
            r, d = batch["rew"].reshape(T * B, 1), batch["done"].reshape(T * B, 1)
            if lean:
                mean, log_std = model.actor.params(x)  # [TB, act] each: the update's one trunk pass
            # 2. the dual-KL critic, then the divergence of the policy's actions (gradient into the actor)
            dual_loss = x.new_zeros(())
            if c.brac:
                for _ in range(c.dual_steps):
                    with torch.no_grad():
                        a_pi, _ = model.actor.sample(mean.detach(), log_std.detach()) if lean else model.actor(x)
                    dual_loss = dual_critic_loss(model.dual, x, a, a_pi, c.gp_weight)
                    _step(optimizer, dual_loss, model.dual)
            if lean:
                a_new, log_pi = model.actor.sample(mean, log_std)
            else:
                a_new, log_pi = model.actor(x)
                mean, log_std = model.actor.params(x)
            div = dual_divergence(model.dual, x, a, a_new) if c.brac else None
            # 3. CLUB's fit, 4. the encoder
            sa = torch.cat([batch["ctx_obs"], batch["ctx_act"]], -1)  # [T, N, obs + act]
            with amp():
                club_loss = c.club_fit_weight * model.club.nll_loss(sa, codes.detach(), batch["ctx_mask"]).float()
            _step(optimizer, club_loss, model.club)
            with amp():
                mi = model.club.upper_bound(sa, codes, batch["ctx_mask"]).float()
            focal = distance_metric_loss(z, batch["task"])
            _step(optimizer, c.club_weight * mi + c.focal_weight * focal, model.encoder)
            # 5. Q, V, the actor
            with torch.no_grad():
                y = q_target(r, d, model.vf_target(x2), c.reward_scale, c.gamma)
            q1, q2 = model.qf(x, a)
            q_loss = F.mse_loss(q1, y) + F.mse_loss(q2, y)
            _step(optimizer, q_loss, model.qf)
            min_q = torch.min(*model.qf(x, a_new))  # [TB, 1] with the updated Qs
            v_loss = F.mse_loss(model.vf(x), v_target(min_q, log_pi))
            _step(optimizer, v_loss, model.vf)
            soft_update(model.vf_target, model.vf, c.tau)
            pi_loss = actor_loss(log_pi, min_q, div, model.penalty.value, mean, log_std)
            _step(optimizer, pi_loss, model.actor)
            # 6. alpha's dual step
            if c.brac:
                model.penalty.step(div)
            parts = {"loss": (q_loss + v_loss + pi_loss).detach(), "q_loss": q_loss.detach(),
                     "v_loss": v_loss.detach(), "actor_loss": pi_loss.detach(), "club_loss": club_loss.detach(),
                     "club_mi": mi.detach(), "focal_loss": focal.detach(), "q_mean": q1.detach().mean(),
                     "log_pi": log_pi.detach().mean()}
            if c.brac:
                parts.update(dual_loss=dual_loss.detach(), divergence=div.detach().mean(),
                             penalty=model.penalty.value.detach().clone())
            return parts, None

        return update

    # ------------------------------------------------------------------ evaluation
    def test_prompts(self, model: nn.Module, cfg: Config, ecfg: EvalConfig, fam: TaskFamily,
                     prompts: Mapping[int, Sequence[Episode]], tasks: list[int], rng: np.random.Generator, seed: int,
                     norm: StateNorm, info: RunInfo, target: float | np.ndarray, device: torch.device,
                     policy: Callable[[list[dict[str, np.ndarray]]], Policy]) -> TestPrompts:
        """``eval.csro_context=demos``: one random prompt episode of each test task, whole, as its context (the
        few-shot protocol); ``own``: CSRO's exploration protocol (:func:`explore_contexts`)."""
        if ecfg.csro_context == "own":
            tic = time.perf_counter()
            contexts, per_env = explore_contexts(model, fam, tasks, ecfg, seed, device)
            return TestPrompts({}, per_env * len(contexts), prompt_s=time.perf_counter() - tic, env_prompts=contexts)
        return super().test_prompts(model, cfg, ecfg, fam, prompts, tasks, rng, seed, norm, info, target, device,
                                    policy)

    def evaluates_own(self, cfg: Config, ecfg: EvalConfig) -> bool:
        """``eval.csro_context=own``: the context from CSRO's own exploration of the test task."""
        return ecfg.csro_context == "own"

    def result_extras(self, cfg: Config, ecfg: EvalConfig, per_seed: list[dict[str, Any]]) -> dict[str, Any]:
        out: dict[str, Any] = {"csro_context": ecfg.csro_context}
        if ecfg.csro_context == "own":
            first = per_seed[0] if per_seed else {"online_episodes_used": 0, "per_task": {0: 0}}
            out.update(csro_own_steps=ecfg.csro_own_steps, csro_explore_trajs=ecfg.csro_explore_trajs,
                       online_episodes_per_task=int(first["online_episodes_used"]) // len(first["per_task"]),
                       timing={"prompt_s": [s.get("prompt_s", 0.0) for s in per_seed]})
        return out



EXPLORE_SEED_OFFSET = 7_000_000
"""Seeds of CSRO's exploration rollouts start here, so their env resets never repeat an evaluation seed's."""


class ExplorePolicy:
    """CSRO's exploration episode: uniform random actions while ``start + t < random_until``, then the actor's
    stochastic actions on ``cat(s, z)``; it records every env's (s, a, r), the actions in the networks' units
    (the actor's box), and sends the env ``action_map.to_env`` of them (None: the same)."""

    def __init__(self, actor: TanhGaussianActor, z: torch.Tensor, start: int, random_until: float,
                 seed: int, device: torch.device | str, action_map: ActionMap | None = None) -> None:
        self.actor, self.z, self.start, self.random_until = actor, z, int(start), float(random_until)
        self.action_map = action_map
        self.rng = np.random.default_rng(seed)
        self.gen = torch.Generator(device=device).manual_seed(int(seed))
        self.device = torch.device(device)
        self.obs: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self.rew: list[np.ndarray] = []

    def reset(self, n: int) -> None:
        self.obs, self.actions, self.rew = [], [], []

    @torch.inference_mode()
    def _choose(self, obs: np.ndarray, t: int) -> np.ndarray:
        low, high = self.actor.low.cpu().numpy(), self.actor.high.cpu().numpy()
        if self.start + t < self.random_until:
            return self.rng.uniform(low, high, size=(obs.shape[0], low.shape[0])).astype(np.float32)
        x = torch.cat([torch.as_tensor(obs, dtype=torch.float32, device=self.device), self.z], -1)
        mean, log_std = self.actor.params(x)
        u = mean + log_std.exp() * torch.randn(mean.shape, generator=self.gen, device=self.device)
        return (self.actor.center + self.actor.scale * torch.tanh(u)).float().cpu().numpy()

    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        a = self._choose(obs, t)
        self.obs.append(np.array(obs, np.float32))
        self.actions.append(a)
        return a if self.action_map is None else self.action_map.to_env(a)

    def observe(self, rewards: np.ndarray) -> None:
        self.rew.append(np.asarray(rewards, np.float32))

    def transitions(self) -> dict[str, np.ndarray]:
        """``ctx_obs [N, T, obs]``, ``ctx_act [N, T, act]``, ``ctx_rew [N, T, 1]`` of this episode."""
        return {"ctx_obs": np.stack(self.obs, 1), "ctx_act": np.stack(self.actions, 1),
                "ctx_rew": np.stack(self.rew, 1)[..., None]}


def explore_contexts(model: CSRO, fam: TaskFamily, tasks: list[int], ecfg: EvalConfig, seed: int,
                     device: torch.device | str) -> tuple[list[dict[str, np.ndarray]], int]:
    """CSRO's own test protocol (``rlkit/samplers/util.py``'s non-prior collection), up to the episode it reports.

    With L the episode length, S = ``csro_own_steps`` and E = ``csro_explore_trajs``, the protocol runs
    ``ceil(S / L)`` iterations of (an exploration episode added to the context, a deterministic evaluation
    episode with the current task vector), the task vector recomputed from the whole context after every
    iteration from the E-th on, and reports the last evaluation episode. Exploration j's actions are random
    while (the evaluation steps so far + its own step) < S / 2, then the actor's stochastic ones with the
    current task vector (zeros, the prior, before the first recompute). Only the episodes the reported return
    depends on are run — explorations 1 .. ceil(S/L) − 1; the earlier evaluation episodes and the last
    exploration change nothing it depends on — and the budget returned counts every episode the protocol
    spends before the reported one: 2 ceil(S/L) − 1 per env. Returns one context per env (tasks x episodes) and
    that per-env budget. Families whose episodes end early are not supported (none of lpdt's does): the
    protocol counts full-length episodes.
    """
    L, S, E = fam.max_episode_steps, ecfg.csro_own_steps, ecfg.csro_explore_trajs
    iters = -(-S // L)
    if iters - 1 < E:
        raise ConfigError(f"eval.csro_own_steps={S} gives {iters} iteration(s) of {L}-step episodes, too few to "
                          f"explore eval.csro_explore_trajs={E} episodes before the reported one; raise "
                          f"eval.csro_own_steps to at least {(E + 1) * L}")
    n = len(tasks) * ecfg.episodes
    z = torch.zeros(n, model.encoder.z_dim, device=device)
    parts: list[dict[str, np.ndarray]] = []
    for j in range(1, iters):
        explore_seed = EXPLORE_SEED_OFFSET + seed * 1000 + j  # env resets apart from every evaluation seed's
        pol = ExplorePolicy(model.actor, z, (j - 1) * L, 0.5 * S, explore_seed, device,
                            action_map=model.action_map)
        run_batched(fam, tasks, ecfg.episodes, pol, explore_seed, vector_env=ecfg.vector_env)
        parts.append(pol.transitions())
        if j >= E:
            ctx = {k: np.concatenate([p[k] for p in parts], 1) for k in parts[0]}
            ctx["ctx_mask"] = np.ones(ctx["ctx_rew"].shape[:2], bool)
            with torch.inference_mode():
                z = model.task_vector(to_torch(ctx, device))
    # CSRO codes (s, a, r) only: its contexts carry no s' (the key is filled with s for the stacking)
    contexts = [{**{k: ctx[k][i] for k in ("ctx_obs", "ctx_act", "ctx_rew")},
                 "ctx_next_obs": ctx["ctx_obs"][i], "ctx_mask": ctx["ctx_mask"][i]} for i in range(n)]
    return contexts, 2 * iters - 1
