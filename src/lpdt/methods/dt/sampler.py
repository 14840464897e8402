"""Vectorised batch sampler for prompt decision transformers (docs/design.md, §2, §6).

All episodes of all training tasks are concatenated into flat arrays once
(states, actions, rewards, precomputed returns-to-go, timesteps). A batch is
then pure index arithmetic: choose an episode and a start step per sample,
build ``[B, K]`` gather indices, and read everything with one fancy-index per
array. There is no Python loop over samples.

Windows are **left-padded** (Prompt-DT's convention): a window that runs past
the end of its episode keeps its real steps at the right end and puts padding
(mask 0, zeros) in front, so the last token is always the newest step.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from lpdt.data.arrays import StateNorm, returns_to_go, to_torch  # noqa: F401  (to_torch: the samplers' torch step)
from lpdt.data.storage import Episode
from lpdt.errors import DataError
from lpdt.learners.base import SeededSampler


def prompt_start(ep_len: np.ndarray, length: int, window: str, rng: np.random.Generator) -> np.ndarray:
    """Start step of a ``length``-step prompt window in episodes of ``ep_len [B]`` steps.

    ``random``: uniform over the starts whose window fits the episode (0 when it is shorter), as
    panxulab/LPDT's ``--segment random``; ``end``: mxu34/prompt-dt's ``max(0, T - K* - 1)``, the K*
    steps before the episode's last one.
    """
    ep_len = np.asarray(ep_len, np.int64)
    if window == "end":
        return np.maximum(ep_len - length - 1, 0)
    if window != "random":
        raise ValueError(f"prompt window {window!r} must be random or end")
    last = np.maximum(ep_len - length, 0)
    return (rng.random(ep_len.shape) * (last + 1)).astype(np.int64)


def window_at(ep: Episode, start: int, length: int, rtg: str = "episode") -> dict[str, np.ndarray]:
    """The ``length``-step window of ``ep`` from ``start`` as raw arrays (left-padded; what
    :class:`lpdt.methods.dt.policy.DTPolicy` takes as a prompt).

    ``rtg``: ``episode`` — the episode's return-to-go at each step; ``window`` — the rewards summed
    from each step to the window's last step only (panxulab/LPDT's ``discount_cumsum(rewards[window])``).
    """
    T = len(ep.rewards)
    n = min(length, T - start)
    sl, pad = slice(start, start + n), length - n
    if rtg == "window":
        ret = returns_to_go(ep.rewards[sl])  # [n]
    elif rtg == "episode":
        ret = returns_to_go(ep.rewards)[sl]
    else:
        raise ValueError(f"prompt return-to-go {rtg!r} must be window or episode")

    def lp(x: np.ndarray) -> np.ndarray:
        return np.concatenate([np.zeros((pad, *x.shape[1:]), x.dtype), x], axis=0)

    return {
        "states": lp(ep.observations[sl].astype(np.float32)), "actions": lp(ep.actions[sl].astype(np.float32)),
        "rtg": lp(ret.astype(np.float32)), "timesteps": lp(np.arange(start, start + n, dtype=np.int64)),
        "mask": np.concatenate([np.zeros(pad, np.int64), np.ones(n, np.int64)]),
    }


def model_inputs(
    states: np.ndarray, actions: np.ndarray, rtg: np.ndarray, timesteps: np.ndarray, mask: np.ndarray,
    norm: StateNorm, rtg_scale: float,
) -> dict[str, np.ndarray]:
    """Raw window arrays ``[B, L, ...]`` -> what the model reads: normalised states, scaled
    returns-to-go ``[B, L, 1]``, zeros at padding. Shared by training batches and evaluation."""
    m = mask.astype(np.float32)
    return {
        "states": norm.apply(states) * m[..., None],  # [B, L, obs]
        "actions": actions * m[..., None],  # [B, L, act]
        "rtg": (rtg / rtg_scale * m)[..., None],  # [B, L, 1]
        "timesteps": np.where(mask.astype(bool), timesteps, 0),  # [B, L]
        "mask": mask.astype(np.int64),  # [B, L]
    }


class EpisodeTable:
    """Flat arrays over every episode of a set of tasks, with per-episode offsets."""

    def __init__(self, episodes: Mapping[int, Sequence[Episode]], tasks: Sequence[int]) -> None:
        self.tasks = [int(t) for t in tasks]
        eps: list[Episode] = []
        ep_task: list[int] = []
        for ti, t in enumerate(self.tasks):
            got = list(episodes.get(t, []))
            if not got:
                raise DataError(f"no episodes for task {t}; re-run `lpdt collect` for this family")
            eps.extend(got)
            ep_task.extend([ti] * len(got))
        lengths = np.array([len(e.rewards) for e in eps], dtype=np.int64)
        if (lengths < 1).any():
            raise DataError("an episode with no steps was found; the dataset is corrupt — delete it and re-collect")
        self.ep_len = lengths  # [E]
        self.ep_start = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)  # [E]
        self.ep_task = np.asarray(ep_task, dtype=np.int64)  # [E] index into self.tasks
        self.states = np.concatenate([e.observations for e in eps]).astype(np.float32)  # [N, obs]
        self.actions = np.concatenate([e.actions for e in eps]).astype(np.float32)  # [N, act]
        self.rewards = np.concatenate([e.rewards for e in eps]).astype(np.float32)  # [N]
        self.rtg = np.concatenate([returns_to_go(e.rewards) for e in eps])  # [N]
        self.timesteps = np.concatenate([np.arange(n) for n in lengths]).astype(np.int64)  # [N]
        # episodes of each task as an index array, padded into a [n_tasks, max_eps] table
        counts = np.bincount(self.ep_task, minlength=len(self.tasks))
        self.task_ep_count = counts  # [n_tasks]
        table = np.zeros((len(self.tasks), counts.max()), dtype=np.int64)
        for ti in range(len(self.tasks)):
            table[ti, : counts[ti]] = np.flatnonzero(self.ep_task == ti)
        self.task_eps = table  # [n_tasks, max_eps]

    def sample_episodes(self, task_idx: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One uniformly drawn episode per entry of ``task_idx`` (indices into ``tasks``)."""
        pick = (rng.random(task_idx.shape) * self.task_ep_count[task_idx]).astype(np.int64)
        return self.task_eps[task_idx, pick]

    def windows(self, ep: np.ndarray, start: np.ndarray, length: int) -> tuple[np.ndarray, np.ndarray]:
        """Left-padded gather indices ``[B, length]`` and mask for windows beginning at ``start``.

        A window holds ``n = min(length, ep_len - start)`` real steps placed at the right end.
        """
        n_valid = np.minimum(length, self.ep_len[ep] - start)  # [B]
        j = np.arange(length)[None, :]  # [1, L]
        pad = (length - n_valid)[:, None]  # [B, 1]
        offset = start[:, None] + j - pad  # [B, L] step inside the episode
        mask = j >= pad  # [B, L]
        idx = self.ep_start[ep][:, None] + np.clip(offset, 0, None)  # [B, L]
        idx = np.where(mask, idx, 0)
        return idx, mask

    def gather(
        self, idx: np.ndarray, mask: np.ndarray, norm: StateNorm, rtg_scale: float, rtg: str = "episode"
    ) -> dict[str, np.ndarray]:
        """Normalised, masked arrays for gather indices (padding is zero everywhere).

        ``rtg="window"``: returns-to-go within each window (to its last real step, which is always the
        right-most column) instead of the episode's: ``R_ep[i] - R_ep[last] + r[last]``.
        """
        ret = self.rtg[idx]  # [B, L]
        if rtg == "window":
            last = idx[:, -1]  # [B]: windows are left-padded, so the last column is real
            ret = ret - (self.rtg[last] - self.rewards[last])[:, None]
        elif rtg != "episode":
            raise ValueError(f"prompt return-to-go {rtg!r} must be window or episode")
        return model_inputs(self.states[idx], self.actions[idx], ret, self.timesteps[idx], mask, norm, rtg_scale)


class PromptBatchSampler(SeededSampler):
    """Draws Prompt-DT batches: ``batch_per_task`` sequences of every training task.

    Each sequence is a prompt of ``prompt_len`` steps (a window of a random prompt-set episode of
    the same task: ``prompt_window`` random or at the episode's end, with the episode's or the
    window's own return-to-go, ``prompt_rtg``) followed by ``context_len`` steps of a training
    episode of that task. With ``second_prompt=True`` an independently drawn second prompt of the
    same task is added (InfoNCE's positive pair).
    """

    def __init__(
        self,
        episodes: Mapping[int, Sequence[Episode]],
        prompts: Mapping[int, Sequence[Episode]],
        tasks: Sequence[int],
        *,
        context_len: int,
        prompt_len: int,
        batch_per_task: int,
        rtg_scale: float,
        norm: StateNorm | None = None,
        max_timestep: int | None = None,
        second_prompt: bool = False,
        prompt_rtg: str = "episode",
        prompt_window: str = "random",
        seed: int = 0,
    ) -> None:
        self.tasks = [int(t) for t in tasks]
        self.data = EpisodeTable(episodes, self.tasks)
        self.prompts = EpisodeTable(prompts, self.tasks)
        # statistics from the training episodes only (never test tasks, never prompts of other tasks)
        self.norm = norm or StateNorm.from_episodes({t: episodes[t] for t in self.tasks})
        self.K, self.Kp = int(context_len), int(prompt_len)
        self.batch_per_task = int(batch_per_task)
        self.rtg_scale = float(rtg_scale)
        self.max_timestep = max_timestep
        self.second_prompt = second_prompt
        self.prompt_rtg, self.prompt_window = prompt_rtg, prompt_window
        self.rng = np.random.default_rng(seed)

    @property
    def batch_size(self) -> int:
        return self.batch_per_task * len(self.tasks)

    def _prompt(self, task_idx: np.ndarray) -> dict[str, np.ndarray]:
        table = self.prompts
        ep = table.sample_episodes(task_idx, self.rng)
        start = prompt_start(table.ep_len[ep], self.Kp, self.prompt_window, self.rng)  # [B]
        idx, mask = table.windows(ep, start, self.Kp)
        return table.gather(idx, mask, self.norm, self.rtg_scale, self.prompt_rtg)

    def sample(self) -> dict[str, np.ndarray]:
        """One batch as numpy arrays (see :meth:`sample_torch` for tensors)."""
        task_idx = np.repeat(np.arange(len(self.tasks)), self.batch_per_task)  # [B]
        ep = self.data.sample_episodes(task_idx, self.rng)
        start = (self.rng.random(ep.shape) * self.data.ep_len[ep]).astype(np.int64)  # any step
        idx, mask = self.data.windows(ep, start, self.K)
        batch = self.data.gather(idx, mask, self.norm, self.rtg_scale)
        if self.max_timestep is not None:
            batch["timesteps"] = np.minimum(batch["timesteps"], self.max_timestep - 1)
        for k, v in self._prompt(task_idx).items():
            batch[f"prompt_{k}"] = v
        if self.second_prompt:
            for k, v in self._prompt(task_idx).items():
                batch[f"prompt2_{k}"] = v
        batch["task_index"] = task_idx
        return batch

