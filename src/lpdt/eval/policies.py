"""Evaluation policies of the Reinformer and EDT variants, and the per-variant policy factory (via the learners).

Both keep :class:`~lpdt.eval.rollout.DTPolicy`'s per-env history (normalised states,
actions, returns) and prompt; they differ in what fills the return slot R_t and in
how many batched forwards a step takes (all envs in every forward):

- :class:`ReinformerPolicy` (``rein_inference=predicted``, the default): forward 1
  predicts R̂_t at the state token s_t; R̂_t is written into the history at step t;
  forward 2 reads a_t at that return token. Two forwards per env step.
  ``rein_inference=target``: R_t is the DT-style target minus the rewards so far and
  the action comes from one forward.
- :class:`EDTPolicy`: forward 1 holds every env once per searched history length
  (``N × H`` rows); per env the length with the highest predicted return wins; forward
  2 (predicted mode) runs the chosen truncated histories with R̂_t written at step t.
  Target mode reads the action of the chosen length from forward 1.
"""

from __future__ import annotations

import numpy as np
import torch

from lpdt.config import EvalConfig, ModelConfig
from lpdt.data.sampler import StateNorm
from lpdt.eval.rollout import DTPolicy
from lpdt.models.edt import best_length, expand_lengths, truncate_history


class ReinformerPolicy(DTPolicy):
    """Reinformer inference: predict the return first, condition the action on it."""

    def __init__(self, *args: object, rein_inference: str = "predicted", **kwargs: object) -> None:
        """DTPolicy's arguments; ``rein_inference``: ``predicted`` or ``target``."""
        super().__init__(*args, **kwargs)
        self.mode = rein_inference

    @torch.inference_mode()
    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        self.record(obs, t)
        if self.mode == "predicted":
            # R_t's slot does not matter yet: the return is read at s_t, which precedes R_t
            ret = self.model(self.context(t), with_reg=False)["return"][:, -1]  # [N]
            self.rtg[:, t] = ret.float().cpu().numpy()
        action = self.model(self.context(t), with_reg=False)["action"][:, -1].float().cpu().numpy()  # [N, act]
        self.actions[:, t] = action
        return action


class EDTPolicy(DTPolicy):
    """EDT inference: search history lengths in one stacked forward, act from the best one."""

    def __init__(
        self, *args: object, lengths: list[int], rein_inference: str = "predicted", **kwargs: object
    ) -> None:
        """DTPolicy's arguments; ``lengths``: searched history lengths (longest first)."""
        super().__init__(*args, **kwargs)
        self.lengths = [min(int(h), self.K) for h in lengths]
        self.mode = rein_inference
        self.chosen: np.ndarray | None = None
        """History length each env acted from at the last step ``[N]`` (for inspection)."""

    @torch.inference_mode()
    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        self.record(obs, t)
        batch = self.context(t)  # [N, K, ...]
        n, H = obs.shape[0], len(self.lengths)
        out = self.model(expand_lengths(batch, self.lengths), with_reg=False)  # rows n * H + j
        ret = out["return"][:, -1].float().reshape(n, H)  # [N, H] max return per length at s_t
        j = best_length(ret)  # [N]
        rows = torch.arange(n, device=j.device)
        keep = torch.as_tensor(self.lengths, device=j.device)[j]  # [N]
        self.chosen = keep.cpu().numpy()
        if self.mode == "predicted":
            self.rtg[:, t] = ret[rows, j].cpu().numpy()
            chosen = truncate_history(self.context(t), keep)
            action = self.model(chosen, with_reg=False)["action"][:, -1]  # [N, act]
        else:
            action = out["action"][:, -1].reshape(n, H, -1)[rows, j]  # [N, act]
        action = action.float().cpu().numpy()
        self.actions[:, t] = action
        return action


def make_policy(
    model: torch.nn.Module, mcfg: ModelConfig, ecfg: EvalConfig, prompts: list[dict[str, np.ndarray]],
    norm: StateNorm, rtg_scale: float, target: float | np.ndarray, max_steps: int, act_dim: int,
    device: torch.device | str = "cpu",
) -> DTPolicy:
    """The evaluation policy of ``mcfg.variant`` for envs prompted by ``prompts``: its learner's
    (``lpdt/learners/``; an unknown variant is a ConfigError, never a silent fallback).

    ``ecfg.fast`` (default) picks the KV-cached twin of each sequence model's policy (``eval/fast.py``, same
    actions).
    """
    from lpdt.learners import get_learner

    return get_learner(mcfg).make_policy(model, mcfg, ecfg, prompts, norm, rtg_scale, target, max_steps, act_dim,
                                         device)
