"""One task-conditioned SAC over all tasks of a family (``collect.backend=multitask``).

Why: per-task SAC learns each task from its own experience only; on Cheetah-vel, 50 agents
of 30k steps each still stand nearly still. One agent whose actor and critics take the
task parameter as an input (the target velocity, the direction, the goal) shares what it
learns about running across the 50 velocities, so the same compute goes much further.

The algorithm is SAC exactly as in :mod:`lpdt.collect.sac_ensemble` (same losses, fixed
entropy coefficient, twin critics, Polyak targets, one gradient step per environment step),
with three differences:

- inputs are ``[s, z_t]``: the observation and the task's parameter vector (``task_vectors``);
  with ``collect.task_frame``, ``[s @ A_t, z_t]``: the observation in the task's own frame
  (``obs_maps``, the family's ``sac_obs_map``; replay keeps the raw observations);
- replay keeps one row per task (``[T, capacity, ...]``, as the ensemble), and each
  minibatch of ``batch_size`` transitions is drawn uniformly *across* tasks and positions;
- every step all T tasks' envs act once, and the agent then takes one gradient step, so
  T transitions enter replay per update (the ensemble takes one step per task).

Checkpoints keep lpdt's per-task actor format (``ACTOR_KEYS``, plain two-layer MLPs), so
scoring, medium/expert picks and rollouts are unchanged: the task input enters only the
first layer, ``[s, z] @ W + b = s @ W_s + (b + z @ W_z)``, so task ``t``'s actor is the
shared network with the bias ``b + z_t @ W_z`` folded in — the same function, exactly. A task frame
folds the same way: ``(s @ A_t) @ W_s = s @ (A_t @ W_s)``, so task ``t``'s first weight is ``A_t @ W_s``.

Resume caveat: a collection that stopped after some tasks' checkpoint files were written
retrains the rest together as a smaller multitask set (their own network).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from lpdt.collect.sac_ensemble import EnsembleSAC
from lpdt.errors import ConfigError


def task_vectors(family: Any, task_ids: Sequence[int]) -> np.ndarray:
    """``[T, z]`` float vectors of the tasks (each family's ``sac_task_vector``: by default the values of
    ``task_params``, keys sorted, flattened).

    Cheetah-vel: the target velocity; Cheetah-dir: the direction; Point-robot and Reach: the goal; Ant-dir:
    the goal direction's unit vector (cos θ, sin θ). Families whose parameters are not numbers are refused.
    """
    rows = []
    for t in task_ids:
        params = family.task_params(int(t))
        try:
            row = np.asarray(family.sac_task_vector(int(t)), np.float32).ravel()
        except (TypeError, ValueError):
            raise ConfigError(
                f"collect.backend=multitask conditions SAC on the task parameters, but {family.name} task {t} has "
                f"non-numeric parameters {params!r}; use collect.backend=ensemble (per-task SAC)") from None
        rows.append(row)
    if not rows or len({r.shape for r in rows}) != 1 or rows[0].size == 0:
        raise ConfigError(f"collect.backend=multitask: {family.name}'s tasks have no common numeric parameter vector; "
                          "use collect.backend=ensemble")
    return np.stack(rows).astype(np.float32)


class MultiTaskSAC(EnsembleSAC):
    """One actor and twin critics over ``[obs, z]``, with a replay row per task.

    It reuses the ensemble's networks and losses with one member (``n = 1``): a minibatch
    is ``[1, B, obs + z]``.
    """

    def __init__(
        self,
        z: np.ndarray,
        obs_dim: int,
        act_dim: int,
        hidden: int = 256,
        lr: float = 3e-4,
        gamma: float = 0.99,
        tau: float = 0.005,
        ent_coef: float = 0.2,
        batch_size: int = 256,
        capacity: int = 1_000_000,
        seed: int = 0,
        device: str | torch.device = "cpu",
        obs_maps: np.ndarray | None = None,
    ) -> None:
        torch.nn.Module.__init__(self)
        self.n_tasks, self.z_dim = int(z.shape[0]), int(z.shape[1])
        self._build_networks(1, obs_dim + self.z_dim, act_dim, hidden, lr, gamma, tau, ent_coef, batch_size, seed,
                             device)
        self.env_obs_dim = obs_dim
        self.register_buffer("z", torch.as_tensor(z, dtype=torch.float32, device=self.device))  # [T, z]
        self._build_replay(self.n_tasks, capacity, obs_dim)
        maps = None  # [T, obs, obs]: obs @ A_t is task t's frame
        if obs_maps is not None:
            maps = torch.as_tensor(np.asarray(obs_maps), dtype=torch.float32, device=self.device)
            if maps.shape != (self.n_tasks, obs_dim, obs_dim):
                raise ConfigError(f"obs_maps must be [{self.n_tasks}, {obs_dim}, {obs_dim}] (one map per task), "
                                  f"got {list(maps.shape)}")
        self.register_buffer("obs_maps", maps)

    def _with_task(self, obs: torch.Tensor, tasks: torch.Tensor) -> torch.Tensor:
        """``[..., obs]`` and task rows ``[...]`` -> ``[..., obs + z]`` (obs in each task's frame, if any)."""
        if self.obs_maps is not None:
            obs = torch.einsum("...i,...ij->...j", obs, self.obs_maps[tasks])
        return torch.cat([obs, self.z[tasks]], -1)

    @torch.no_grad()
    def act(self, obs: torch.Tensor) -> torch.Tensor:
        """One exploration action per task ``[T, act]`` for ``obs [T, obs_dim]`` (row t is task t)."""
        x = self._with_task(obs, torch.arange(self.n_tasks, device=self.device))
        return self.sample(x[None])[0][0]

    def sample_batch(self) -> tuple[torch.Tensor, ...]:
        """``batch_size`` transitions drawn uniformly over (task, position): o, a, r, o2, d as ``[1, B, ...]``."""
        b = self.batch_size
        ti = torch.randint(0, self.n_tasks, (b,), generator=self.gen, device=self.device)
        pi = torch.randint(0, self.size, (b,), generator=self.gen, device=self.device)
        o = self._with_task(self.buf_obs[ti, pi], ti)
        o2 = self._with_task(self.buf_next[ti, pi], ti)
        return o[None], self.buf_act[ti, pi][None], self.buf_rew[ti, pi][None], o2[None], self.buf_done[ti, pi][None]

    def actor_state(self) -> dict[str, torch.Tensor]:
        """Per-task actors ``[T, ...]`` in the checkpoint format: the task input folded into the first bias."""
        shared = super().actor_state()  # [1, ...]; l0.weight [1, obs + z, h]
        w0 = shared["l0.weight"][0]
        d = self.env_obs_dim
        bias0 = shared["l0.bias"][0] + self.z.detach().cpu() @ w0[d:]  # [T, h]
        out = {k: v.expand(self.n_tasks, *v.shape[1:]).clone() for k, v in shared.items()}
        if self.obs_maps is None:
            out["l0.weight"] = w0[:d].expand(self.n_tasks, d, w0.shape[1]).clone()
        else:  # (s @ A_t) @ W_s = s @ (A_t @ W_s)
            out["l0.weight"] = (self.obs_maps.detach().cpu() @ w0[:d]).contiguous()
        out["l0.bias"] = bias0.contiguous()
        return out
