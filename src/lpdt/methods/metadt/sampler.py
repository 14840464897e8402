"""Meta-DT's batches: Prompt-DT windows plus per-step transition histories and the complementary prompt.

Everything stays index arithmetic over :class:`~lpdt.methods.dt.sampler.EpisodeTable`'s flat arrays:

- ``hist_*`` (:func:`histories`): for each step of a window, the h steps before it in its own
  episode (zeros before the episode starts, and under padding) — what the context encoder reads;
- the prompt (:meth:`MetaDTSampler._prompt`): a random prompt-set episode of the same task, and in
  it the K*-step window where the frozen world model's prediction error is largest (``select=max``)
  or one drawn ∝ that error (``select=proportional``); the windows' scores are computed once, after
  the world-model stage (:meth:`MetaDTSampler.set_world`);
- no prompt keys at all while ``model.metadt.prompt=none`` (zero-shot) or during the first
  ``no_prompt_steps`` batches (Meta-DT's warm-up): the model then sees no prompt tokens;
- world-model batches (:func:`transition_batch`): single transitions (s, a, r, s') with their histories.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import torch

from lpdt.config import Config
from lpdt.data.arrays import StateNorm, to_torch
from lpdt.data.storage import Episode
from lpdt.errors import DataError
from lpdt.methods.dt.sampler import EpisodeTable, PromptBatchSampler
from lpdt.methods.metadt.model import history_offsets, segment_scores, step_errors


def next_states_flat(episodes: Mapping[int, Sequence[Episode]], tasks: Sequence[int]) -> np.ndarray:
    """The state after every step, ``[N, obs]``, in :class:`EpisodeTable`'s order (the last step's is the
    episode's ``last_observation``, or its last observation repeated when unknown)."""
    out = []
    for t in tasks:
        for ep in episodes[int(t)]:
            last = ep.observations[-1] if ep.last_observation is None else ep.last_observation
            out.append(np.concatenate([ep.observations[1:], np.asarray(last, np.float32)[None]], axis=0))
    return np.concatenate(out).astype(np.float32)


def histories(table: EpisodeTable, idx: np.ndarray, valid: np.ndarray, norm: StateNorm,
              horizon: int) -> dict[str, np.ndarray]:
    """``hist_states [*, h, obs]`` (normalised), ``hist_actions [*, h, act]``, ``hist_rewards [*, h, 1]`` of
    flat step indices ``idx [*]`` (``valid [*]`` False: padding, all zeros)."""
    off = history_offsets(horizon)  # [h]
    ok = valid[..., None] & (table.timesteps[idx][..., None] + off >= 0)  # [*, h] inside the episode
    hidx = np.where(ok, idx[..., None] + off, 0)  # [*, h]
    m = ok[..., None].astype(np.float32)  # [*, h, 1]
    return {
        "hist_states": norm.apply(table.states[hidx]) * m,  # [*, h, obs]
        "hist_actions": table.actions[hidx] * m,  # [*, h, act]
        "hist_rewards": table.rewards[hidx][..., None] * m,  # [*, h, 1]
    }


def transition_batch(table: EpisodeTable, next_states: np.ndarray, idx: np.ndarray, norm: StateNorm,
                     horizon: int) -> dict[str, np.ndarray]:
    """World-model inputs and targets of flat steps ``idx [B]``: s, a, r, s' and the histories."""
    return {
        "states": norm.apply(table.states[idx]),  # [B, obs]
        "actions": table.actions[idx],  # [B, act]
        "rewards": table.rewards[idx],  # [B]
        "next_states": norm.apply(next_states[idx]),  # [B, obs]
        **histories(table, idx, np.ones(idx.shape, bool), norm, horizon),
    }


def episode_transitions(ep: Episode, norm: StateNorm, horizon: int) -> dict[str, np.ndarray]:
    """:func:`transition_batch` of every step of one episode (``[T, ...]``)."""
    table = EpisodeTable({0: [ep]}, [0])
    return transition_batch(table, next_states_flat({0: [ep]}, [0]), np.arange(len(ep)), norm, horizon)




def episode_errors(world: torch.nn.Module, ep: Episode, norm: StateNorm, horizon: int, state_weight: float,
                   device: torch.device | str = "cpu") -> np.ndarray:
    """The world model's prediction error at every step of ``ep`` ``[T]``."""
    batch = to_torch(episode_transitions(ep, norm, horizon), device)
    return step_errors(world, batch, state_weight).float().cpu().numpy()


class MetaDTSampler(PromptBatchSampler):
    """:class:`PromptBatchSampler` with histories, the complementary prompt and prompt-free phases."""

    def __init__(self, episodes: Mapping[int, Sequence[Episode]], prompts: Mapping[int, Sequence[Episode]],
                 tasks: Sequence[int], *, horizon: int, prompt_mode: str = "complementary", select: str = "max",
                 no_prompt_steps: int = 0, state_weight: float = 1.0, **kwargs: Any) -> None:
        """PromptBatchSampler's arguments, plus Meta-DT's (``model.metadt.*``)."""
        super().__init__(episodes, prompts, tasks, **kwargs)
        self.h = int(horizon)
        self.prompt_mode, self.select, self.no_prompt_steps = prompt_mode, select, int(no_prompt_steps)
        self.state_weight = float(state_weight)
        self.next_states = next_states_flat(episodes, self.tasks)  # [N, obs]
        self.prompt_next = next_states_flat(prompts, self.tasks)  # [N_prompt, obs]
        self.draws = 0
        """Batches drawn so far (restored on resume with the RNG), for the prompt-free warm-up."""
        self.scores: np.ndarray | None = None  # [E_prompt, S] window scores, NaN past an episode's windows
        self.first: np.ndarray | None = None  # [E_prompt] start of each episode's first window

    # ------------------------------------------------------------------ the complementary prompt
    def set_world(self, world: torch.nn.Module, device: torch.device | str = "cpu") -> None:
        """Score every window of every prompt-set episode with the (trained, frozen) world model."""
        tab = self.prompts
        batch = transition_batch(tab, self.prompt_next, np.arange(len(tab.rewards)), self.norm, self.h)
        err = step_errors(world, to_torch(batch, device), self.state_weight).float().cpu().numpy()  # [N_prompt]
        rows, first = [], []
        for e in range(len(tab.ep_len)):
            sc, f = segment_scores(err[tab.ep_start[e]: tab.ep_start[e] + tab.ep_len[e]], self.Kp, self.h)
            rows.append(sc)
            first.append(f)
        width = max(len(r) for r in rows)
        self.scores = np.full((len(rows), width), np.nan)
        for i, r in enumerate(rows):
            self.scores[i, : len(r)] = r
        self.first = np.asarray(first, np.int64)

    def prompt_starts(self, ep: np.ndarray) -> np.ndarray:
        """Start step of the complementary window in each prompt episode ``ep [B]``."""
        if self.scores is None or self.first is None:
            raise DataError("Meta-DT's sampler has no world-model scores yet: train the world model first "
                            "(lpdt train runs its stage before the policy)")
        sc = self.scores[ep]  # [B, S]
        if self.select == "max":
            return self.first[ep] + np.nanargmax(sc, axis=1)
        w = np.nan_to_num(sc, nan=0.0)
        tot = w.sum(1, keepdims=True)
        n_valid = (~np.isnan(sc)).sum(1, keepdims=True)
        p = np.where(tot > 0, w / np.where(tot > 0, tot, 1.0), (~np.isnan(sc)) / n_valid)  # [B, S]
        u = self.rng.random(len(ep))[:, None]
        k = np.minimum((u > np.cumsum(p, axis=1)).sum(1), n_valid[:, 0] - 1)
        return self.first[ep] + k

    def _prompt(self, task_idx: np.ndarray) -> dict[str, np.ndarray]:
        table = self.prompts
        ep = table.sample_episodes(task_idx, self.rng)
        idx, mask = table.windows(ep, self.prompt_starts(ep), self.Kp)
        return table.gather(idx, mask, self.norm, self.rtg_scale, self.prompt_rtg)

    def uses_prompt(self) -> bool:
        """Whether the next batch carries a prompt (few-shot, past the warm-up)."""
        return self.prompt_mode == "complementary" and self.draws >= self.no_prompt_steps

    # ------------------------------------------------------------------ batches
    def sample(self) -> dict[str, np.ndarray]:
        """Trajectory windows with ``hist_*``; the complementary prompt unless prompt-free now."""
        with_prompt = self.uses_prompt()
        self.draws += 1
        task_idx = np.repeat(np.arange(len(self.tasks)), self.batch_per_task)  # [B]
        ep = self.data.sample_episodes(task_idx, self.rng)
        start = (self.rng.random(ep.shape) * self.data.ep_len[ep]).astype(np.int64)
        idx, mask = self.data.windows(ep, start, self.K)  # [B, K]
        batch = self.data.gather(idx, mask, self.norm, self.rtg_scale)
        if self.max_timestep is not None:
            batch["timesteps"] = np.minimum(batch["timesteps"], self.max_timestep - 1)
        batch.update(histories(self.data, idx, mask, self.norm, self.h))  # [B, K, h, ...]
        if with_prompt:
            batch.update({f"prompt_{k}": v for k, v in self._prompt(task_idx).items()})
            if self.second_prompt:
                batch.update({f"prompt2_{k}": v for k, v in self._prompt(task_idx).items()})
        batch["task_index"] = task_idx
        return batch

    def world_batch(self, rng: np.random.Generator, size: int) -> dict[str, np.ndarray]:
        """``size`` transitions drawn uniformly over every training step (world-model stage)."""
        idx = rng.integers(0, len(self.data.rewards), size=size)
        return transition_batch(self.data, self.next_states, idx, self.norm, self.h)

    def rng_state(self) -> dict:
        return {"bit_generator": self.rng.bit_generator.state, "draws": self.draws}

    def set_rng_state(self, state: dict) -> None:
        if "bit_generator" in state:
            self.rng.bit_generator.state = state["bit_generator"]
            self.draws = int(state.get("draws", 0))
        else:
            self.rng.bit_generator.state = state


def metadt_sampler_args(cfg: Config) -> dict[str, Any]:
    """The extra :class:`MetaDTSampler` arguments of a config."""
    m = cfg.model.metadt
    return {"horizon": m.horizon, "prompt_mode": m.prompt, "select": m.select, "no_prompt_steps": m.no_prompt_steps,
            "state_weight": m.state_weight}
