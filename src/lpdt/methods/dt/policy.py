"""The DT family's evaluation policies: :class:`DTPolicy` (Prompt-DT, LPDT), Reinformer's and EDT's.

:class:`DTPolicy` keeps each env's history (normalised states, actions, returns-to-go) and its prompt window
(:func:`prompt_window`, drawn as the training sampler draws them) and acts from the last K steps, one batched
forward for all envs per step; their exact KV-cached twins are ``fast.py``. Reinformer's and EDT's keep the
same history and prompt; they differ in what fills the return slot R_t and in how many batched forwards a step
takes (all envs in every forward):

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

from lpdt.data.arrays import StateNorm
from lpdt.data.storage import Episode
from lpdt.methods.dt.edt import best_length, expand_lengths, truncate_history
from lpdt.methods.dt.sampler import model_inputs, prompt_start, window_at


def prompt_window(
    ep: Episode, length: int, rng: np.random.Generator, rtg: str = "episode", window: str = "random"
) -> dict[str, np.ndarray]:
    """A ``length``-step prompt window of a prompt episode (left-padded): ``window`` random or at the
    episode's end, with the episode's or the window's own returns-to-go (``rtg``), as the training
    sampler draws them (:func:`lpdt.methods.dt.sampler.prompt_start`, :func:`~lpdt.methods.dt.sampler.window_at`)."""
    T = len(ep.rewards)
    if window == "random":  # one integer draw, as before the option existed (evaluations stay reproducible)
        start = int(rng.integers(0, T - min(length, T) + 1))
    else:
        start = int(prompt_start(np.array([T]), length, window, rng)[0])
    return window_at(ep, start, length, rtg)


class DTPolicy:
    """Decision-transformer policy: keeps each env's history and acts from the last K steps.

    ``prompts[i]`` is env i's prompt (from :func:`prompt_window`). The return-to-go starts
    at ``target`` (a number, or one per env ``[N]``) and each reward is subtracted from it (DT's
    conditioning).
    """

    def __init__(
        self, model: torch.nn.Module, prompts: list[dict[str, np.ndarray]], norm: StateNorm,
        rtg_scale: float, target: float | np.ndarray, context_len: int, max_steps: int, act_dim: int,
        device: torch.device | str = "cpu",
    ) -> None:
        self.model, self.norm, self.scale = model, norm, float(rtg_scale)
        # one initial return-to-go for all envs, or one per env ([N]: eval.target=dataset_max)
        self.target = np.asarray(target, np.float32) if np.ndim(target) else float(target)
        self.K, self.T, self.act_dim = int(context_len), int(max_steps), act_dim
        self.device = torch.device(device)
        s = {k: np.stack([p[k] for p in prompts]) for k in prompts[0]}  # each [N, K*, ...]
        inputs = model_inputs(s["states"], s["actions"], s["rtg"], np.minimum(s["timesteps"], max_steps - 1),
                              s["mask"], norm, self.scale)
        self.prompt = {f"prompt_{k}": torch.from_numpy(np.ascontiguousarray(v)).to(self.device)
                       for k, v in inputs.items()}

    def reset(self, n: int) -> None:
        obs_dim = self.norm.mean.shape[0]
        self.states = np.zeros((n, self.T, obs_dim), np.float32)  # normalised
        self.actions = np.zeros((n, self.T, self.act_dim), np.float32)
        self.rtg = np.zeros((n, self.T + 1), np.float32)
        self.rtg[:, 0] = self.target / self.scale
        self.t = 0

    def _window(self, x: np.ndarray, t: int) -> tuple[np.ndarray, np.ndarray]:
        """Last K steps up to and including t, left-padded: ``[N, K, ...]`` and mask ``[K]``."""
        idx = np.arange(t - self.K + 1, t + 1)  # [K]
        mask = idx >= 0
        out = x[:, np.clip(idx, 0, None)]
        out[:, ~mask] = 0
        return out, mask

    def record(self, obs: np.ndarray, t: int) -> None:
        """Store step t's observations ``[N, obs]`` (normalised with the training tasks' statistics)."""
        self.t = t
        self.states[:, t] = self.norm.apply(obs)

    @torch.inference_mode()
    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        self.record(obs, t)
        batch = self.context(t)
        action = self.model(batch, with_reg=False)["action"][:, -1].float().cpu().numpy()  # [N, act]
        self.actions[:, t] = action
        return action

    def context(self, t: int) -> dict[str, torch.Tensor]:
        """The model input at step t: the prompt and the last K steps of every env's history."""
        n = self.states.shape[0]
        s, mask = self._window(self.states, t)  # [N, K, obs]
        a, _ = self._window(self.actions, t)  # [N, K, act]; a_t itself is still 0 (unused: causal)
        r, _ = self._window(self.rtg[:, : self.T], t)  # [N, K]
        steps = np.arange(t - self.K + 1, t + 1)
        batch = {
            "states": torch.from_numpy(s),
            "actions": torch.from_numpy(a),
            "rtg": torch.from_numpy(r)[..., None],
            "timesteps": torch.from_numpy(np.broadcast_to(np.where(mask, steps, 0), (n, self.K)).copy()),
            "mask": torch.from_numpy(np.broadcast_to(mask, (n, self.K)).astype(np.int64).copy()),
        }
        batch = {k: v.to(self.device) for k, v in batch.items()}
        batch.update(self.prompt)
        return batch

    def observe(self, rewards: np.ndarray) -> None:
        self.rtg[:, self.t + 1] = self.rtg[:, self.t] - rewards / self.scale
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


