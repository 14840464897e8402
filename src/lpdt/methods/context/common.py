"""What the context-based offline meta-RL learners (CORRO, CSRO) share: transitions, contexts, stages, policy.

These methods have no sequence model: a task encoder turns a *context* (transitions (s, a, r, s') of one
task) into a task vector z, and an offline actor-critic acts on ``cat(s, z)``. They read the same data, tasks,
ratios and evaluation as every lpdt method:

- :class:`TransitionTable` — every training task's offline episodes as flat transitions (raw states and rewards,
  as both references feed them; ``s'`` of an episode's last step is its final observation, ``done`` its
  ``terminated`` flag);
- :class:`ContextSampler` — one update's batch: ``meta_batch`` distinct training tasks, ``batch_size``
  transitions of each (uniform, with replacement) and a context of each — CORRO: one whole random episode of
  the task (``offline_learner.py``'s ``sample_context``), CSRO: ``context_batch`` uniform transitions;
- :class:`ContextPolicy` — the evaluation policy: each env's context (the test task's prompt episode,
  :func:`context_of`) encoded once at the start, then deterministic actions ``actor.act(cat(s, z))``;
- :class:`ActionMap` — the networks' action units (``model.<section>.actions``): [-1, 1] by default, mapped
  from and to the env's box at the boundary, as both references' env wrappers do.

Test-time context (both methods, docs/fidelity.md): one random episode of the test task's prompt (expert
demonstration) set per evaluation seed — the same few-shot information every other lpdt method gets; the
references use one offline trajectory of the test task (CORRO) or their own exploration (CSRO's protocol).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np
import torch
from torch import nn

from lpdt.config import Config, EvalConfig, ModelConfig
from lpdt.data.arrays import to_torch
from lpdt.data.storage import Episode
from lpdt.errors import ConfigError
from lpdt.learners.base import Learner, SeededSampler, TestPrompts, TrainingData
from lpdt.methods.context.config import ACTION_UNITS

if TYPE_CHECKING:
    from lpdt.data.arrays import StateNorm
    from lpdt.envs.base import TaskFamily
    from lpdt.envs.rollout import Policy
    from lpdt.runs import RunInfo

CONTEXT_KEYS = ("ctx_obs", "ctx_act", "ctx_rew", "ctx_next_obs", "ctx_mask")
"""Batch keys of a context: ``[T, N, obs]``, ``[T, N, act]``, ``[T, N, 1]``, ``[T, N, obs]``, ``[T, N]`` (bool)."""


class ActionMap:
    """The affine map between the env's action box ``[low, high]`` and the box every network works in.

    ``units=unit`` (the default): the actor, the critics, the encoders, the CVAE, CLUB and the dual critic all see
    actions in [-1, 1] — the data's and the contexts' actions come in as ``(a_env - center) / scale``
    (:meth:`to_net`), and the actor's go out as ``center + scale · a`` (:meth:`to_env`) at the env boundary, as
    PKU-RL/CORRO's and MoreanP/CSRO's ``NormalizedBoxEnv`` wrappers do. ``units=env``: the env's own units
    everywhere (Point-robot's ±0.1; the runs made before the option). Where the box is already [-1, 1] (every
    MuJoCo and Meta-World family) both settings are the identity and the arrays pass through untouched.
    """

    def __init__(self, low: Sequence[float] | np.ndarray, high: Sequence[float] | np.ndarray,
                 units: str = "unit") -> None:
        if units not in ACTION_UNITS:
            raise ConfigError(f"action units {units!r}: choose one of {', '.join(ACTION_UNITS)}")
        self.low, self.high = np.asarray(low, np.float32), np.asarray(high, np.float32)
        if self.low.shape != self.high.shape or not bool((self.high > self.low).all()):
            raise ValueError(f"action box must have high > low everywhere, got {self.low} / {self.high}")
        self.units = units
        self.identity = units == "env" or bool((self.low == -1).all() and (self.high == 1).all())
        self.center, self.scale = (self.high + self.low) / 2, (self.high - self.low) / 2

    @property
    def net_box(self) -> tuple[np.ndarray, np.ndarray]:
        """``(low, high)`` of the networks' actions: [-1, 1], or the env's box with ``units=env``."""
        if self.units == "env":
            return self.low, self.high
        return -np.ones_like(self.low), np.ones_like(self.high)

    def to_net(self, a: np.ndarray) -> np.ndarray:
        """Env actions ``[..., act]`` -> the networks' units (float32)."""
        a = np.asarray(a, np.float32)
        return a if self.identity else ((a - self.center) / self.scale).astype(np.float32)

    def to_env(self, a: np.ndarray) -> np.ndarray:
        """The networks' actions ``[..., act]`` -> env actions (float32)."""
        a = np.asarray(a, np.float32)
        return a if self.identity else (self.center + self.scale * a).astype(np.float32)

    def context_to_net(self, ctx: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        """A context (:data:`CONTEXT_KEYS`) with its ``ctx_act`` in the networks' units (a new dict)."""
        return {**ctx, "ctx_act": self.to_net(ctx["ctx_act"])}


def episode_transitions(ep: Episode) -> dict[str, np.ndarray]:
    """One episode as transitions: ``obs, next_obs [T, obs]``, ``act [T, act]``, ``rew, done [T, 1]``."""
    obs = ep.observations.astype(np.float32)
    last = obs[-1] if ep.last_observation is None else np.asarray(ep.last_observation, np.float32)
    nxt = np.concatenate([obs[1:], last[None]], axis=0)
    done = np.zeros((len(ep), 1), np.float32)
    done[-1, 0] = float(ep.terminated)
    return {"obs": obs, "act": ep.actions.astype(np.float32), "rew": ep.rewards.astype(np.float32)[:, None],
            "next_obs": nxt, "done": done}


def context_of(episodes: Sequence[Episode]) -> dict[str, np.ndarray]:
    """A context from whole episodes (concatenated): the keys of :data:`CONTEXT_KEYS` without the task axis."""
    tr = [episode_transitions(e) for e in episodes]
    cat = {k: np.concatenate([t[k] for t in tr]) for k in ("obs", "act", "rew", "next_obs")}
    return {"ctx_obs": cat["obs"], "ctx_act": cat["act"], "ctx_rew": cat["rew"], "ctx_next_obs": cat["next_obs"],
            "ctx_mask": np.ones(len(cat["rew"]), bool)}


def stack_contexts(contexts: Sequence[Mapping[str, np.ndarray]]) -> dict[str, np.ndarray]:
    """Contexts of different lengths -> one batch ``[B, N_max, ...]``, right-padded with zeros (``ctx_mask`` false)."""
    n = max(len(c["ctx_mask"]) for c in contexts)
    out = {}
    for k in CONTEXT_KEYS:
        first = contexts[0][k]
        arr = np.zeros((len(contexts), n, *first.shape[1:]), first.dtype)
        for i, c in enumerate(contexts):
            arr[i, : len(c[k])] = c[k]
        out[k] = arr
    return out


class TransitionTable:
    """Every training task's transitions, flat per task, and its episodes' spans (for whole-episode contexts);
    actions in the networks' units of ``action_map`` (None: as stored)."""

    def __init__(self, episodes: Mapping[int, Sequence[Episode]], tasks: Sequence[int],
                 action_map: ActionMap | None = None) -> None:
        self.tasks = [int(t) for t in tasks]
        self.data: list[dict[str, np.ndarray]] = []
        self.spans: list[np.ndarray] = []  # per task: [n_episodes, 2] start, end
        for t in self.tasks:
            eps = list(episodes[t])
            if not eps:
                raise ConfigError(f"training task {t} has no episodes at this train.ratio; raise train.ratio")
            tr = [episode_transitions(e) for e in eps]
            flat = {k: np.concatenate([x[k] for x in tr]) for k in tr[0]}
            if action_map is not None:
                flat["act"] = action_map.to_net(flat["act"])
            self.data.append(flat)
            ends = np.cumsum([len(e) for e in eps])
            self.spans.append(np.stack([ends - np.array([len(e) for e in eps]), ends], axis=1))

    def size(self, i: int) -> int:
        return int(self.data[i]["rew"].shape[0])

    def draw(self, i: int, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """``n`` uniform transitions of task index ``i`` (with replacement)."""
        idx = rng.integers(self.size(i), size=n)
        return {k: v[idx] for k, v in self.data[i].items()}

    def episode(self, i: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """One random whole episode of task index ``i``, as a context."""
        s, e = self.spans[i][int(rng.integers(len(self.spans[i])))]
        d = self.data[i]
        return {"ctx_obs": d["obs"][s:e], "ctx_act": d["act"][s:e], "ctx_rew": d["rew"][s:e],
                "ctx_next_obs": d["next_obs"][s:e], "ctx_mask": np.ones(e - s, bool)}

    def uniform_context(self, i: int, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """``n`` uniform transitions of task index ``i`` as a context."""
        d = self.draw(i, n, rng)
        return {"ctx_obs": d["obs"], "ctx_act": d["act"], "ctx_rew": d["rew"], "ctx_next_obs": d["next_obs"],
                "ctx_mask": np.ones(n, bool)}

    def pooled(self, n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        """``n`` transitions drawn uniformly over every task's data (the CVAE's batches), with ``task`` indices."""
        sizes = np.array([self.size(i) for i in range(len(self.tasks))])
        flat = rng.integers(sizes.sum(), size=n)
        task = np.searchsorted(np.cumsum(sizes), flat, side="right")
        local = flat - np.concatenate([[0], np.cumsum(sizes)[:-1]])[task]
        out = {k: np.stack([self.data[t][k][j] for t, j in zip(task, local, strict=True)]) for k in self.data[0]}
        out["task"] = task.astype(np.int64)
        return out


class ContextSampler(SeededSampler):
    """One update's batch for a context-based learner (see the module docstring); its own seeded RNG, so a
    resumed run draws the batches the uninterrupted run would have."""

    def __init__(self, table: TransitionTable, meta_batch: int, batch_size: int, context: str,
                 context_batch: int = 0, seed: int = 0) -> None:
        if context not in ("episode", "uniform"):
            raise ValueError(f"context must be 'episode' or 'uniform', got {context!r}")
        self.table, self.batch_size, self.context, self.context_batch = table, batch_size, context, context_batch
        self.meta_batch = min(int(meta_batch), len(table.tasks))
        self.rng = np.random.default_rng([int(seed), 7])

    def sample(self) -> dict[str, np.ndarray]:
        """``obs, next_obs [T, B, obs]``, ``act [T, B, act]``, ``rew, done [T, B, 1]``, ``task [T]`` (indices into
        the training tasks) and the context keys (:data:`CONTEXT_KEYS`, ``[T, N, ...]``)."""
        tasks = self.rng.choice(len(self.table.tasks), size=self.meta_batch, replace=False)
        draws = [self.table.draw(int(i), self.batch_size, self.rng) for i in tasks]
        out = {k: np.stack([d[k] for d in draws]) for k in draws[0]}
        if self.context == "episode":
            ctx = [self.table.episode(int(i), self.rng) for i in tasks]
        else:
            ctx = [self.table.uniform_context(int(i), self.context_batch, self.rng) for i in tasks]
        out.update(stack_contexts(ctx))
        out["task"] = tasks.astype(np.int64)
        return out





def expand_task(z: torch.Tensor, n: int) -> torch.Tensor:
    """One task vector per task ``[T, z]`` -> one per transition of its batch ``[T, n, z]``."""
    return z.unsqueeze(1).expand(-1, n, -1)


# --------------------------------------------------------------------------- evaluation

class ContextPolicy:
    """Deterministic actions of an actor on ``cat(s, z)``, z encoded once per env from its context.

    ``encode(batch) -> z [N, z]`` takes the stacked contexts (:func:`stack_contexts`, as tensors, actions in the
    networks' units); ``actor`` has ``act(x) -> [N, act]`` in those units, mapped to the env's by ``action_map``
    (None: as they are). Contexts are the env prompts of :meth:`Learner.test_prompts` (one per env).
    """

    def __init__(self, encode: Callable[[dict[str, torch.Tensor]], torch.Tensor], actor: nn.Module,
                 contexts: list[dict[str, np.ndarray]], device: torch.device | str = "cpu",
                 action_map: ActionMap | None = None) -> None:
        self.encode, self.actor, self.device = encode, actor, torch.device(device)
        self.action_map = action_map
        self.contexts = to_torch(stack_contexts(contexts), self.device)
        self.z: torch.Tensor | None = None

    def reset(self, n: int) -> None:
        if n != self.contexts["ctx_mask"].shape[0]:
            raise ValueError(f"{n} envs but {self.contexts['ctx_mask'].shape[0]} contexts")
        with torch.inference_mode():
            self.z = self.encode(self.contexts)  # [N, z]

    @torch.inference_mode()
    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        x = torch.cat([torch.as_tensor(obs, dtype=torch.float32, device=self.device), self.z], dim=-1)
        a = self.actor.act(x).float().cpu().numpy()
        return a if self.action_map is None else self.action_map.to_env(a)

    def observe(self, rewards: np.ndarray) -> None:
        """Nothing: the task vector stays fixed for the episode (both references' few-shot protocol)."""


# --------------------------------------------------------------------------- the learners' common skeleton

class ContextLearner(Learner):
    """What CORRO's and CSRO's learners share: their options section (``model.<section>``), the context sampler,
    one module of every network, the parameter counts by part, the few-shot test context and the policy.

    A subclass sets ``variant``, ``section``, ``model_cls`` and ``context`` (``episode``: one whole episode of the
    task, CORRO; ``uniform``: ``context_batch`` uniform transitions, CSRO) and writes its stages and update.
    """

    prompted = False
    section: ClassVar[str] = ""
    model_cls: ClassVar[Callable[..., nn.Module]]
    context: ClassVar[str] = "episode"

    def options(self, cfg: Config) -> Any:
        """The run's ``model.<section>``."""
        return getattr(cfg.model, self.section)

    def _context_rows(self, c: Any) -> int:
        return int(c.context_batch) if self.context == "uniform" else 0

    def step_batch(self, cfg: Config, n_train_tasks: int) -> int:
        """Transitions in one update: ``meta_batch`` tasks (at most the training tasks) x (``batch_size`` for the
        actor-critic, + ``context_batch`` for the encoder where the context is uniform transitions)."""
        c = self.options(cfg)
        return min(c.meta_batch, n_train_tasks) * (c.batch_size + self._context_rows(c))

    def make_sampler(self, cfg: Config, data: TrainingData) -> ContextSampler:
        """The context sampler over the training tasks' transitions, actions in the networks' units."""
        c = self.options(cfg)
        amap = ActionMap(*data.family.action_bounds(), units=c.actions)
        return ContextSampler(TransitionTable(data.episodes, data.tasks, amap), c.meta_batch, c.batch_size,
                              self.context, context_batch=self._context_rows(c), seed=cfg.train.seed)

    @staticmethod
    def run_action_map(cfg: Config, info: RunInfo, section: str) -> ActionMap:
        """The run's :class:`ActionMap`: its family's box (``info``) and ``model.<section>.actions``."""
        high = np.asarray(info.action_high, np.float32)
        low = -high if info.action_low is None else np.asarray(info.action_low, np.float32)
        return ActionMap(low, high, units=getattr(cfg.model, section).actions)

    def build_model(self, cfg: Config, info: RunInfo) -> nn.Module:
        """Every network, the actor's box the networks' (:class:`ActionMap`), which the model keeps as
        ``model.action_map`` for the test contexts and the policy."""
        torch.manual_seed(cfg.train.seed)
        amap = self.run_action_map(cfg, info, self.section)
        low, high = (torch.from_numpy(b.copy()) for b in amap.net_box)
        model = self.model_cls(self.options(cfg), info.obs_dim, info.act_dim, low, high)
        model.action_map = amap
        return model

    def param_counts(self, model: nn.Module) -> dict[str, int]:
        parts = {k: sum(p.numel() for p in m.parameters()) for k, m in model.parts().items()}
        total = sum(p.numel() for p in model.parameters())
        return {"trainable": sum(parts.values()), "total": total, "transformer_trainable": 0, "transformer_total": 0,
                **parts}

    def test_prompts(self, model: nn.Module, cfg: Config, ecfg: EvalConfig, fam: TaskFamily,
                     prompts: Mapping[int, Sequence[Episode]], tasks: list[int], rng: np.random.Generator, seed: int,
                     norm: StateNorm, info: RunInfo, target: float | np.ndarray, device: torch.device,
                     policy: Callable[[list[dict[str, np.ndarray]]], Policy]) -> TestPrompts:
        """One random prompt episode of each test task, whole, as its context (the few-shot protocol), its actions
        in the networks' units."""
        amap: ActionMap = model.action_map
        return TestPrompts({t: amap.context_to_net(context_of([prompts[t][int(rng.integers(len(prompts[t])))]]))
                            for t in tasks})

    def make_policy(self, model: nn.Module, mcfg: ModelConfig, ecfg: EvalConfig,
                    env_prompts: list[dict[str, np.ndarray]], norm: StateNorm, rtg_scale: float,
                    target: float | np.ndarray, max_steps: int, act_dim: int, device: torch.device | str) -> Policy:
        return ContextPolicy(model.task_vector, model.actor, env_prompts, device, action_map=model.action_map)
