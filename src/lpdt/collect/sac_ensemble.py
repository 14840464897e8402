"""Soft Actor-Critic for T tasks at once, as one batched network ensemble (the fast path; docs/design.md, §6).

Why hand-written: Stable-Baselines3 trains one agent per process and has no multi-task
batched SAC; running 50 small agents one by one spends nearly all its time in Python
overhead and tiny matrix products. Here every layer is a *batched* linear layer with
parameters ``[E, in, out]`` (``torch.baddbmm``), so one call computes all tasks' layers.

It is the same algorithm as SB3's SAC with Meta-DT's settings (docs/design.md, §4; the values:
docs/fidelity.md), per task: tanh-squashed Gaussian actor (log-std clamped to [-20, 2], log-prob
with the tanh correction), actions rescaled to the env's bounds, twin critics with Polyak-averaged
targets, a fixed entropy coefficient, uniform random actions for the first
``learning_starts`` steps, then one gradient step per environment step. Tasks never mix:
each task has its own replay rows (one tensor ``[T, capacity, ...]``), its own minibatch,
and its own parameter slices; losses are *summed* over tasks, so each slice receives
exactly its own task's gradient, and Adam's update is element-wise (no coupling). No
gradient clipping (it would couple tasks through the global norm; SB3's SAC has none).
Results depend on the seed and on which tasks share an ensemble (shared random streams).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
import torch
from torch import nn

from lpdt.collect.policy import LOG_STD_MAX, LOG_STD_MIN, TrainResult
from lpdt.data.storage import Episode


class BatchedLinear(nn.Module):
    """``E`` independent linear layers applied at once: ``[E, B, in] -> [E, B, out]``."""

    def __init__(self, n: int, d_in: int, d_out: int, generator: torch.Generator | None = None) -> None:
        super().__init__()
        bound = 1.0 / math.sqrt(d_in)  # nn.Linear's default init, per member
        self.weight = nn.Parameter(torch.empty(n, d_in, d_out).uniform_(-bound, bound, generator=generator))
        self.bias = nn.Parameter(torch.empty(n, 1, d_out).uniform_(-bound, bound, generator=generator))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.baddbmm(self.bias, x, self.weight)


class BatchedMLP(nn.Module):
    """ReLU MLP of batched linear layers; ``sizes = [in, h1, ..., out]``, no activation on the output."""

    def __init__(self, n: int, sizes: Sequence[int], generator: torch.Generator | None = None) -> None:
        super().__init__()
        pairs = zip(sizes[:-1], sizes[1:], strict=True)
        self.layers = nn.ModuleList(BatchedLinear(n, a, b, generator) for a, b in pairs)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        for i, layer in enumerate(self.layers):
            x = layer(x)
            if i < len(self.layers) - 1:
                x = torch.relu_(x)  # in place: baddbmm's backward does not need its output
        return x


def squash_log_prob(u: torch.Tensor, eps: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """log π(tanh(u)) for ``u = mu + std * eps``: Gaussian log-density minus log|d tanh/du|, summed."""
    gauss = -0.5 * eps.pow(2) - log_std - 0.5 * math.log(2 * math.pi)
    log_det = 2.0 * (math.log(2.0) - u - nn.functional.softplus(-2.0 * u))  # log(1 - tanh(u)^2), stable
    return (gauss - log_det).sum(-1)


class EnsembleSAC(nn.Module):
    """Actors and twin critics of ``n_tasks`` SAC agents, with their replay buffers."""

    def __init__(
        self,
        n_tasks: int,
        obs_dim: int,
        act_dim: int,
        hidden: int = 128,
        lr: float = 3e-4,
        gamma: float = 0.99,
        tau: float = 0.005,
        ent_coef: float = 0.2,
        batch_size: int = 256,
        capacity: int = 1_000_000,
        seed: int = 0,
        device: str | torch.device = "cpu",
    ) -> None:
        super().__init__()
        self._build_networks(n_tasks, obs_dim, act_dim, hidden, lr, gamma, tau, ent_coef, batch_size, seed, device)
        self._build_replay(n_tasks, capacity, obs_dim)

    def _build_networks(self, n: int, obs_dim: int, act_dim: int, hidden: int, lr: float, gamma: float, tau: float,
                        ent_coef: float, batch_size: int, seed: int, device: str | torch.device) -> None:
        """``n`` actors and ``2n`` critics over inputs of width ``obs_dim``, their optimisers and RNG."""
        self.n, self.obs_dim, self.act_dim = n, obs_dim, act_dim
        self.gamma, self.tau, self.alpha, self.batch_size = gamma, tau, ent_coef, batch_size
        self.device = torch.device(device)
        g = torch.Generator().manual_seed(seed)
        self.actor_trunk = BatchedMLP(n, [obs_dim, hidden, hidden], g)
        self.actor_head = BatchedLinear(n, hidden, 2 * act_dim, g)  # [mu | log_std]
        # critic member k*n + t is critic k (0 or 1) of member t
        self.critic = BatchedMLP(2 * n, [obs_dim + act_dim, hidden, hidden, 1], g)
        self.critic_target = BatchedMLP(2 * n, [obs_dim + act_dim, hidden, hidden, 1], g)
        self.critic_target.load_state_dict(self.critic.state_dict())
        self.critic_target.requires_grad_(False)
        self.to(self.device)
        self.actor_params = list(self.actor_trunk.parameters()) + list(self.actor_head.parameters())
        # fused Adam: one pass over each (large, memory-bound) parameter tensor; same math
        self.actor_opt = torch.optim.Adam(self.actor_params, lr=lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=lr, fused=True)
        self.gen = torch.Generator(self.device).manual_seed(seed + 1)

    def _build_replay(self, n_tasks: int, capacity: int, obs_dim: int) -> None:
        """Replay buffers, one row per task: ``[T, capacity, ...]``."""
        dev, act_dim = self.device, self.act_dim
        self.capacity, self.size, self.pos = capacity, 0, 0
        self.buf_obs = torch.zeros(n_tasks, capacity, obs_dim, device=dev)
        self.buf_act = torch.zeros(n_tasks, capacity, act_dim, device=dev)
        self.buf_rew = torch.zeros(n_tasks, capacity, device=dev)
        self.buf_next = torch.zeros(n_tasks, capacity, obs_dim, device=dev)
        self.buf_done = torch.zeros(n_tasks, capacity, device=dev)
        self._rows = torch.arange(n_tasks, device=dev)[:, None]  # [T, 1]

    # ------------------------------------------------------------------ networks

    def actor_forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and clamped log-std ``[T, B, act]`` for ``obs [T, B, obs_dim]``."""
        out = self.actor_head(torch.relu_(self.actor_trunk(obs)))  # [T, B, 2*act]
        mu, log_std = out.split(self.act_dim, dim=-1)
        return mu, log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Squashed actions in [-1, 1] ``[T, B, act]`` and their log-probs ``[T, B]``."""
        mu, log_std = self.actor_forward(obs)
        eps = torch.randn(mu.shape, generator=self.gen, device=self.device)
        u = mu + log_std.exp() * eps
        return torch.tanh(u), squash_log_prob(u, eps, log_std)

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """One exploration action per task ``[T, act]`` in [-1, 1] for ``obs [T, obs_dim]``."""
        return self.sample(obs[:, None])[0][:, 0]

    def q_values(self, net: BatchedMLP, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        """Both critics' Q ``[2, T, B]`` for ``obs [T, B, obs]``, ``act [T, B, act]``."""
        x = torch.cat([obs, act], -1).repeat(2, 1, 1)  # [2T, B, obs+act]
        return net(x).view(2, obs.shape[0], -1)  # [2T, B, 1] -> [2, T, B]

    def actor_state(self) -> dict[str, torch.Tensor]:
        """Actor tensors in the checkpoint format (ACTOR_KEYS), ``[T, ...]``, on CPU."""
        l0, l1 = self.actor_trunk.layers
        w, b = self.actor_head.weight.detach(), self.actor_head.bias.detach()[:, 0]  # [T, h, 2a], [T, 2a]
        a = self.act_dim
        out = {"l0.weight": l0.weight, "l0.bias": l0.bias[:, 0], "l1.weight": l1.weight, "l1.bias": l1.bias[:, 0],
               "mu.weight": w[..., :a], "mu.bias": b[..., :a], "log_std.weight": w[..., a:], "log_std.bias": b[..., a:]}
        return {k: v.detach().to("cpu").clone().contiguous() for k, v in out.items()}

    # ------------------------------------------------------------------ replay and update

    def add(self, obs: torch.Tensor, act: torch.Tensor, rew: torch.Tensor, nxt: torch.Tensor,
            done: torch.Tensor) -> None:
        """Store one transition per task (``[T, ...]``; ``act`` in [-1, 1]; ``done`` = terminated)."""
        p = self.pos
        self.buf_obs[:, p], self.buf_act[:, p], self.buf_rew[:, p] = obs, act, rew
        self.buf_next[:, p], self.buf_done[:, p] = nxt, done
        self.pos = (p + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample_batch(self) -> tuple[torch.Tensor, ...]:
        """A minibatch per task from its own replay rows: o, a, r, o2, d, each ``[T, B, ...]``."""
        idx = torch.randint(0, self.size, (self.n, self.batch_size), generator=self.gen, device=self.device)
        rows = self._rows
        return (self.buf_obs[rows, idx], self.buf_act[rows, idx], self.buf_rew[rows, idx],
                self.buf_next[rows, idx], self.buf_done[rows, idx])

    def critic_losses(self, batch: tuple[torch.Tensor, ...]) -> torch.Tensor:
        """Per-task twin-critic TD loss ``[T]`` (SB3's: 0.5 * sum over critics of the batch MSE)."""
        o, a, r, o2, d = batch
        with torch.no_grad():
            a2, logp2 = self.sample(o2)
            q_next = self.q_values(self.critic_target, o2, a2).min(0).values - self.alpha * logp2  # [T, B]
            y = r + self.gamma * (1.0 - d) * q_next
        q = self.q_values(self.critic, o, a)  # [2, T, B]
        return 0.5 * (q - y).pow(2).mean(-1).sum(0)

    def actor_losses(self, obs: torch.Tensor) -> torch.Tensor:
        """Per-task actor loss ``[T]``: mean over the batch of α log π(a|s) − min Q(s, a)."""
        a_pi, logp = self.sample(obs)
        q_pi = self.q_values(self.critic, obs, a_pi).min(0).values  # [T, B]
        return (self.alpha * logp - q_pi).mean(-1)

    def update(self) -> tuple[torch.Tensor, torch.Tensor]:
        """One SAC gradient step for every task; returns (critic, actor) losses summed over tasks.

        The losses come back as detached tensors (no device sync unless the caller reads them).
        """
        batch = self.sample_batch()
        critic_loss = self.critic_losses(batch).sum()  # summed: each task's slice gets its own gradient
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()

        self.critic.requires_grad_(False)  # the actor step needs dQ/da only
        actor_loss = self.actor_losses(batch[0]).sum()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        self.critic.requires_grad_(True)

        with torch.no_grad():
            tgt, src = list(self.critic_target.parameters()), list(self.critic.parameters())
            torch._foreach_lerp_(tgt, src, self.tau)  # target <- target + tau * (online - target)
        return critic_loss.detach(), actor_loss.detach()


def train_ensemble(
    family: Any,
    task_ids: Sequence[int],
    steps: int,
    cfg: Any,
    seed: int,
    device: str | torch.device = "cpu",
    keep_episodes: int = 100,
    progress: Callable[[int], None] | None = None,
    multitask: bool = False,
) -> TrainResult:
    """Train one SAC per task of ``task_ids`` together for ``steps`` env steps each.

    ``cfg`` is a :class:`lpdt.config.CollectConfig` (learning_starts, batch_size, lr, gamma,
    tau, ent_coef, hidden, checkpoint_every, buffer_size). Checkpoints (actor tensors) are
    kept every ``checkpoint_every`` steps and at the last step; the last ``keep_episodes``
    training episodes of each task are kept for the ``replay`` quality. ``progress(n)`` is
    called with the number of env steps (per task) done since its last call.

    ``multitask=True`` trains one task-conditioned SAC over all the tasks instead
    (:class:`lpdt.collect.sac_multitask.MultiTaskSAC`; ``cfg.task_frame``: in each task's own frame);
    the loop is the same: every step, each task's env takes one action, then one gradient step.
    ``cfg.overlap_updates``: that gradient step runs in a second thread while the envs step, on the
    transitions up to the previous step (one transition later than in the plain loop; the same
    random draws in the same order, so a seeded run repeats).
    """
    task_ids = [int(t) for t in task_ids]
    n = len(task_ids)
    low, high = family.action_bounds()
    capacity = min(int(getattr(cfg, "buffer_size", steps)), steps)
    if multitask:
        from lpdt.collect.sac_multitask import MultiTaskSAC, task_vectors

        maps = None
        if getattr(cfg, "task_frame", False):  # each task's observations in its own frame (family.sac_obs_map)
            maps = np.stack([np.asarray(family.sac_obs_map(t), np.float32) for t in task_ids])
        agent: Any = MultiTaskSAC(task_vectors(family, task_ids), family.obs_dim, family.act_dim, cfg.hidden, cfg.lr,
                                  cfg.gamma, cfg.tau, cfg.ent_coef, cfg.batch_size, capacity, seed, device,
                                  obs_maps=maps)
    else:
        agent = EnsembleSAC(n, family.obs_dim, family.act_dim, cfg.hidden, cfg.lr, cfg.gamma, cfg.tau, cfg.ent_coef,
                            cfg.batch_size, capacity, seed, device)
    dev = agent.device
    overlap = bool(getattr(cfg, "overlap_updates", False))
    pool = ThreadPoolExecutor(1, thread_name_prefix="sac-update") if overlap else None
    rng = np.random.default_rng([seed, 0xACE])
    envs = [family.make_env(t) for t in task_ids]
    obs = np.stack([e.reset(seed=int(rng.integers(2**31 - 1)))[0] for e in envs]).astype(np.float32)  # [T, obs]
    cur: list[list[list]] = [[[], [], []] for _ in range(n)]  # per task: obs, actions, rewards so far
    kept: list[deque[Episode]] = [deque(maxlen=max(keep_episodes, 0) or None) for _ in range(n)]
    actor: dict[int, dict[str, torch.Tensor]] = {}
    scale, shift = (high - low) / 2.0, (high + low) / 2.0
    pending = 0
    for step in range(1, steps + 1):
        if step <= cfg.learning_starts:
            a = rng.uniform(-1.0, 1.0, size=(n, family.act_dim)).astype(np.float32)  # [T, act]
        else:
            a = agent.act(torch.as_tensor(obs, device=dev)).cpu().numpy()  # [T, act]
        env_a = (shift + scale * a).astype(np.float32)
        # overlap: this round's gradient step runs in a thread while the envs step (MuJoCo and torch release the
        # GIL); it sees the transitions up to the last round. Acting stays before it, so the random draws keep
        # one order (act, update, act, ...) and a seeded run repeats exactly.
        pending_update = pool.submit(agent.update) if pool is not None and step > cfg.learning_starts else None
        nxt = np.empty_like(obs)  # true next states (before any reset) [T, obs]
        rew = np.empty(n, np.float32)
        term = np.zeros(n, np.float32)
        new_obs = obs.copy()
        for i, env in enumerate(envs):
            o2, r, te, tr, _ = env.step(env_a[i])
            nxt[i], rew[i], term[i], new_obs[i] = o2, r, float(te), o2
            c = cur[i]
            c[0].append(obs[i].copy())
            c[1].append(env_a[i])
            c[2].append(float(r))
            if te or tr:
                if keep_episodes > 0:
                    kept[i].append(Episode(np.asarray(c[0], np.float32), np.asarray(c[1], np.float32),
                                           np.asarray(c[2], np.float32), task_ids[i],
                                           last_observation=np.asarray(o2, np.float32), terminated=bool(te)))
                cur[i] = [[], [], []]
                new_obs[i] = env.reset()[0]
        if pending_update is not None:
            try:
                pending_update.result()  # re-raises what the update raised
            except BaseException:
                pool.shutdown(wait=False)
                raise
        agent.add(*(torch.as_tensor(x, device=dev) for x in (obs, a, rew, nxt, term)))
        obs = new_obs
        if step > cfg.learning_starts and pool is None:
            agent.update()
        if step % cfg.checkpoint_every == 0 or step == steps:
            actor[step] = agent.actor_state()
        pending += 1
        if progress is not None and (pending >= 10 or step == steps):
            progress(pending)
            pending = 0
    if pool is not None:
        pool.shutdown()
    for env in envs:
        env.close()
    episodes = {t: list(k) for t, k in zip(task_ids, kept, strict=True)}
    return TrainResult(task_ids, sorted(actor), actor, episodes, low, high)
