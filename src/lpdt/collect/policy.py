"""The SAC actor as data: checkpoint format, the rollout policy, batched rollouts.

Both SAC paths (Stable-Baselines3 and the batched ensemble) save the same thing: the
actor's tensors for each checkpoint step, stacked over tasks with shapes ``[R, in, out]``
(``R`` policy rows, usually one per task). The actor is SB3's squashed Gaussian: two ReLU
layers, a mean head and a log-std head (clamped to [-20, 2]); the action is
``tanh(u)`` rescaled from [-1, 1] to the env's bounds.

Checkpoint files are safetensors (no pickle): ``<slug>/sac/task-07.safetensors`` holds
``step-00000200/l0.weight`` ... for every checkpoint step, the kept training episodes
(``replay/...``, padded) and a JSON ``lpdt`` metadata entry (steps, bounds, settings).
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from lpdt.data.storage import Episode
from lpdt.errors import DataError
from lpdt.utils import atomic_path, release_freed_memory

ACTOR_KEYS = ("l0.weight", "l0.bias", "l1.weight", "l1.bias", "mu.weight", "mu.bias", "log_std.weight", "log_std.bias")
LOG_STD_MIN, LOG_STD_MAX = -20.0, 2.0


@dataclass
class TrainResult:
    """What one SAC run (one task or an ensemble of tasks) hands to the rollout stage."""

    task_ids: list[int]
    steps: list[int]
    """Checkpoint steps (environment steps per task), increasing."""
    actor: dict[int, dict[str, torch.Tensor]]
    """step -> actor tensors ``[len(task_ids), ...]`` (see ACTOR_KEYS)."""
    episodes: dict[int, list[Episode]] = field(default_factory=dict)
    """task id -> the last training episodes of the agent (for the ``replay`` quality)."""
    low: np.ndarray | None = None
    high: np.ndarray | None = None

    def task_slice(self, i: int) -> dict[int, dict[str, torch.Tensor]]:
        """The checkpoints of the i-th task only (rows ``[i:i+1]``)."""
        return {s: {k: v[i : i + 1].clone() for k, v in w.items()} for s, w in self.actor.items()}


class Policy:
    """A stack of squashed-Gaussian actors, one per row; used for every rollout."""

    def __init__(self, weights: dict[str, torch.Tensor], low: np.ndarray, high: np.ndarray) -> None:
        missing = [k for k in ACTOR_KEYS if k not in weights]
        if missing:
            raise DataError(f"actor checkpoint lacks tensors {missing}")
        self.w = {k: weights[k].detach().to("cpu", torch.float32).contiguous() for k in ACTOR_KEYS}
        self.low = np.asarray(low, np.float32)
        self.high = np.asarray(high, np.float32)
        self.act_dim = int(self.w["mu.bias"].shape[-1])

    @property
    def n_rows(self) -> int:
        """Number of actors in the stack."""
        return int(self.w["l0.weight"].shape[0])

    @classmethod
    def stack(cls, policies: Sequence[Policy]) -> Policy:
        """One policy whose rows are the rows of ``policies`` in order."""
        w = {k: torch.cat([p.w[k] for p in policies], 0) for k in ACTOR_KEYS}
        return cls(w, policies[0].low, policies[0].high)

    def _rows(self, obs: torch.Tensor, r: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Mean and log-std of row ``r`` for ``obs [n, obs_dim]``."""
        w = self.w
        h = torch.relu(torch.addmm(w["l0.bias"][r], obs, w["l0.weight"][r]))
        h = torch.relu(torch.addmm(w["l1.bias"][r], h, w["l1.weight"][r]))
        mu = torch.addmm(w["mu.bias"][r], h, w["mu.weight"][r])
        log_std = torch.addmm(w["log_std.bias"][r], h, w["log_std.weight"][r]).clamp(LOG_STD_MIN, LOG_STD_MAX)
        return mu, log_std

    @torch.inference_mode()
    def act(
        self,
        obs: np.ndarray,
        task_index: int | np.ndarray,
        deterministic: bool = False,
        rng: np.random.Generator | None = None,
        noise: np.ndarray | None = None,
    ) -> np.ndarray:
        """Actions ``[N, act_dim]`` in the env's bounds for ``obs [N, obs_dim]``.

        ``task_index`` is the policy row (one int, or one per observation). Stochastic
        actions draw standard-normal ``noise [N, act_dim]`` from ``rng`` unless given.
        """
        x = torch.as_tensor(np.asarray(obs, np.float32))
        n = x.shape[0]
        idx = np.broadcast_to(np.asarray(task_index, dtype=np.int64), (n,))
        mu = torch.empty(n, self.act_dim)
        log_std = torch.empty(n, self.act_dim)
        for r in np.unique(idx):
            sel = torch.as_tensor(np.nonzero(idx == r)[0])
            mu[sel], log_std[sel] = self._rows(x[sel], int(r))
        if deterministic:
            u = mu
        else:
            if noise is None:
                noise = (rng or np.random.default_rng()).standard_normal((n, self.act_dim))
            u = mu + log_std.exp() * torch.as_tensor(np.asarray(noise, np.float32))
        a = torch.tanh(u).numpy()
        return (self.low + 0.5 * (a + 1.0) * (self.high - self.low)).astype(np.float32)


# --------------------------------------------------------------------------- checkpoint files


def save_task_checkpoints(
    path: str | Path,
    task_id: int,
    actor: dict[int, dict[str, torch.Tensor]],
    episodes: Sequence[Episode],
    low: np.ndarray,
    high: np.ndarray,
    meta: dict[str, Any],
) -> None:
    """Write one task's SAC checkpoints (+ kept training episodes) atomically as safetensors."""
    from safetensors.torch import save_file

    tensors: dict[str, torch.Tensor] = {}
    for step, w in actor.items():
        for k in ACTOR_KEYS:
            tensors[f"step-{int(step):08d}/{k}"] = w[k].detach().cpu().float().contiguous()
    if episodes:
        lengths = np.array([len(e) for e in episodes])
        n, t = len(episodes), int(lengths.max())
        obs = np.zeros((n, t, episodes[0].observations.shape[1]), np.float32)  # [n_ep, T_max, obs_dim]
        act = np.zeros((n, t, episodes[0].actions.shape[1]), np.float32)  # [n_ep, T_max, act_dim]
        rew = np.zeros((n, t), np.float32)
        last = np.zeros((n, obs.shape[2]), np.float32)
        for i, e in enumerate(episodes):
            obs[i, : len(e)], act[i, : len(e)], rew[i, : len(e)] = e.observations, e.actions, e.rewards
            last[i] = e.observations[-1] if e.last_observation is None else e.last_observation
        term = np.array([e.terminated for e in episodes], np.int64)
        for k, v in {"observations": obs, "actions": act, "rewards": rew, "last_observations": last,
                     "lengths": lengths.astype(np.int64), "terminated": term}.items():
            tensors[f"replay/{k}"] = torch.from_numpy(np.ascontiguousarray(v))
    info = {**meta, "task_id": int(task_id), "steps": sorted(int(s) for s in actor),
            "low": np.asarray(low).tolist(), "high": np.asarray(high).tolist()}
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata={"lpdt": json.dumps(info)})


@dataclass
class TaskCheckpoints:
    """One task's checkpoints as read back from disk."""

    task_id: int
    steps: list[int]
    actor: dict[int, dict[str, torch.Tensor]]  # step -> tensors [1, ...]
    episodes: list[Episode]
    low: np.ndarray
    high: np.ndarray
    meta: dict[str, Any]

    def policy(self, step: int) -> Policy:
        """The actor of one checkpoint step as a one-row :class:`Policy`."""
        return Policy(self.actor[step], self.low, self.high)


def load_task_checkpoints(path: str | Path) -> TaskCheckpoints:
    """Read a file written by :func:`save_task_checkpoints`; unreadable or incomplete -> DataError."""
    from safetensors import SafetensorError
    from safetensors.torch import load_file, safe_open

    path = Path(path)
    try:
        with safe_open(str(path), "pt") as f:
            info = json.loads((f.metadata() or {})["lpdt"])
        tensors = load_file(str(path))
        steps = [int(s) for s in info["steps"]]
        actor = {s: {k: tensors[f"step-{s:08d}/{k}"] for k in ACTOR_KEYS} for s in steps}
        task_id = int(info["task_id"])
        low, high = np.asarray(info["low"], np.float32), np.asarray(info["high"], np.float32)
        r = {k.split("/", 1)[1]: v.numpy() for k, v in tensors.items() if k.startswith("replay/")}
        if r and not {"observations", "actions", "rewards", "last_observations", "lengths", "terminated"} <= set(r):
            raise KeyError(f"replay tensors {sorted(r)} are incomplete")
    except (OSError, SafetensorError, KeyError, ValueError, TypeError) as e:
        raise DataError(f"SAC checkpoint file {path} is unreadable ({e}); delete it to retrain that task") from None
    episodes: list[Episode] = []
    for i, n in enumerate(r.get("lengths", [])):
        episodes.append(Episode(r["observations"][i, :n].copy(), r["actions"][i, :n].copy(),
                                r["rewards"][i, :n].copy(), task_id,
                                last_observation=r["last_observations"][i].copy(),
                                terminated=bool(r["terminated"][i])))
    return TaskCheckpoints(task_id, steps, actor, episodes, low, high, info)


# --------------------------------------------------------------------------- rollouts


def rollout(
    policy: Policy,
    family: Any,
    task_ids: Sequence[int],
    n_episodes: int,
    deterministic: bool,
    seeds: Sequence[int],
    envs: dict[int, list[Any]] | None = None,
    noise_scale: float = 1.0,
    max_envs: int | None = None,
) -> list[list[Episode]]:
    """``n_episodes`` episodes of each policy row ``r`` on task ``task_ids[r]``, stepped together.

    Row ``r`` draws its env reset seeds and action noise from ``seeds[r]`` only, so a task's
    episodes do not depend on which other tasks share the batch. ``envs`` caches env
    instances per task between calls. Stochastic actions are ``tanh(mu + noise_scale * std * z)``
    (1: the policy as it is; the same draws ``z`` for every scale). Returns ``[row][episode]``.

    ``max_envs`` bounds the envs open at once (memory: a Meta-World env holds ~21 MiB): the rows
    run in groups of whole rows of at most ``max_envs`` episodes (one row when a row alone has
    more), and cached envs of tasks outside the group are closed to make room. A row's episodes
    are the same in any grouping: its seeds, noise and policy row are its own, and an env's
    episode depends only on its reset seed (tested).
    """
    assert len(task_ids) == policy.n_rows == len(seeds)
    envs = {} if envs is None else envs
    rngs = [np.random.default_rng([int(s), 0x5EED]) for s in seeds]
    out: list[list[Episode]] = [[] for _ in task_ids]
    for group in _row_groups(len(task_ids), n_episodes, max_envs):
        if max_envs is not None:
            _make_room(envs, [int(task_ids[r]) for r in group], n_episodes, max_envs)
        for r, eps in zip(group, _rollout_rows(policy, family, task_ids, group, n_episodes, deterministic, rngs,
                                               envs, noise_scale), strict=True):
            out[r] = eps
    return out


def _row_groups(rows: int, n_episodes: int, max_envs: int | None) -> list[list[int]]:
    """Consecutive rows in groups of at most ``max_envs`` episodes (at least one row each)."""
    per = rows if max_envs is None else max(1, max_envs // max(1, n_episodes))
    return [list(range(i, min(rows, i + per))) for i in range(0, rows, per)]


def _make_room(envs: dict[int, list[Any]], tasks: list[int], n_episodes: int, max_envs: int) -> None:
    """Close cached envs of tasks outside ``tasks`` (oldest first) until the group's envs fit ``max_envs``."""
    need: dict[int, int] = {}
    for t in tasks:
        need[t] = need.get(t, 0) + n_episodes
    total = sum(len(p) for p in envs.values()) + sum(max(0, k - len(envs.get(t, []))) for t, k in need.items())
    evict = []
    for t in envs:  # insertion order: the oldest tasks first
        if total <= max_envs:
            break
        if t not in need:
            evict.append(t)
            total -= len(envs[t])
    for t in evict:
        for env in envs.pop(t):
            env.close()
    if evict:
        release_freed_memory()


def _rollout_rows(
    policy: Policy,
    family: Any,
    task_ids: Sequence[int],
    group: list[int],
    n_episodes: int,
    deterministic: bool,
    rngs: list[np.random.Generator],
    envs: dict[int, list[Any]],
    noise_scale: float,
) -> list[list[Episode]]:
    """The episodes of the policy rows ``group`` (see :func:`rollout`), all stepped together."""
    slots: list[tuple[int, Any]] = []  # (row, env) for each of len(group) * n_episodes episodes
    used: dict[int, int] = {}  # envs of a task already given to earlier rows (a task may repeat)
    for r in group:
        t = int(task_ids[r])
        pool, start = envs.setdefault(t, []), used.get(t, 0)
        used[t] = start + n_episodes
        while len(pool) < start + n_episodes:
            pool.append(family.make_env(t))
        slots.extend((r, pool[start + e]) for e in range(n_episodes))
    n = len(slots)
    row_of = np.array([r for r, _ in slots], np.int64)
    ep_seeds = [int(rngs[r].integers(2**31 - 1)) for r, _ in slots]
    obs = np.stack([env.reset(seed=s)[0] for (_, env), s in zip(slots, ep_seeds, strict=True)]).astype(np.float32)
    buf_o: list[list[np.ndarray]] = [[] for _ in range(n)]
    buf_a: list[list[np.ndarray]] = [[] for _ in range(n)]
    buf_r: list[list[float]] = [[] for _ in range(n)]
    done = np.zeros(n, bool)
    last = [None] * n
    term = np.zeros(n, bool)
    success: list[bool | None] = [None] * n  # info["success"] ever > 0 (Meta-World); None: never reported
    while not done.all():
        live = np.nonzero(~done)[0]
        noise = None
        if not deterministic:
            noise = np.empty((len(live), policy.act_dim))
            for r in np.unique(row_of[live]):
                m = row_of[live] == r
                noise[m] = rngs[r].standard_normal((int(m.sum()), policy.act_dim))
            if noise_scale != 1.0:
                noise *= noise_scale
        acts = policy.act(obs[live], row_of[live], deterministic=deterministic, noise=noise)
        for j, i in enumerate(live):
            o2, rew, te, tr, step_info = slots[i][1].step(acts[j])
            if "success" in step_info:
                success[i] = bool(success[i]) or float(step_info["success"]) > 0
            buf_o[i].append(obs[i].copy())
            buf_a[i].append(acts[j])
            buf_r[i].append(float(rew))
            obs[i] = o2
            if te or tr:
                done[i], term[i], last[i] = True, bool(te), np.asarray(o2, np.float32)
    out: dict[int, list[Episode]] = {r: [] for r in group}
    for i in range(n):
        r = int(row_of[i])
        out[r].append(Episode(np.asarray(buf_o[i], np.float32), np.asarray(buf_a[i], np.float32),
                              np.asarray(buf_r[i], np.float32), int(task_ids[r]),
                              last_observation=last[i], terminated=bool(term[i]), seed=ep_seeds[i],
                              success=success[i]))
    return [out[r] for r in group]
