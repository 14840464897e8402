"""Exact shortcuts for batched evaluation (``eval.fast=true``, the default).

All envs of a rollout step in lockstep, so three shortcuts give the same actions as the plain
path (``eval.fast=false``: the whole prompt + left-padded K-step window recomputed for every env
at every step), to float tolerance:

1. **the prompt is computed once per episode batch**: its tokens come first and attention is
   causal, so their keys/values at every layer depend on the prompt alone. They are computed at
   ``reset`` and kept in a KV cache (:class:`PromptKV`); every later forward starts after them;
2. **while t < K, incremental decoding**: the window holds the whole history, so the token
   sequence of step t is the one of step t−1 plus ``a_{t−1}, R_t, s_t``. Only those three tokens
   go through the backbone (``cache`` / ``past_key_values`` with ``inputs_embeds``) — no left
   padding, no recomputation;
3. **once the window slides** (t ≥ K) the earlier keys/values would be stale (their window
   started one step earlier), so the window is recomputed after the cached prompt, but only up
   to the token the read-out needs (the trailing ``a_t`` placeholder is never run).

Positions: the plain path gives real token i the position ``cumsum(mask) − 1``, i.e. the number
of real tokens before it (prompt padding and window padding skipped). The cached path passes the
same ``position_ids`` explicitly (the prompt's real-token count + the token's index in the
window), so rotary models (Llama, Qwen, SmolLM2) and GPT-2 with kept ``wpe`` see the positions
of the full recompute; GPT-2 without ``wpe`` (lpdt's default) ignores them.

Reinformer (predicted return): the return is read at ``s_t`` after the tokens up to ``s_t``; the
predicted ``R_t`` token is then *appended* to the same cache (one more token) and the action read
there — one step of the sequence, two read-outs, three new tokens in all. EDT: the rows of all
searched history lengths hold different windows, so they run as one padded recompute after the
(per-row repeated) cached prompt, each only as wide as the longest real history ``min(t+1, K)``.

Tokens are read out through the model's own :meth:`~lpdt.methods.dt.prompt_dt.PromptDT.heads`, so a
variant's read-out slots are defined in one place.
"""

from __future__ import annotations

import numpy as np
import torch

from lpdt.methods.dt.edt import best_length
from lpdt.methods.dt.policy import DTPolicy, EDTPolicy, ReinformerPolicy


def supports_fast(model: torch.nn.Module) -> bool:
    """True for lpdt's own models (a backbone with a KV cache); stubs and wrappers take the plain path."""
    backbone = getattr(model, "backbone", None)
    return hasattr(backbone, "forward_cached") and hasattr(model, "traj_embed") and hasattr(model, "heads")


class PromptKV:
    """The prompt's keys/values for ``rows`` rows, and the trajectory tokens cached after them.

    ``window_start`` and ``n_traj`` say which trajectory tokens follow the prompt in the cache:
    tokens ``0 .. n_traj-1`` of the window that begins at step ``window_start`` (3 per step, in
    the model's token order). :meth:`extend` reuses them when the window is the same, else crops
    the cache back to the prompt.
    """

    def __init__(self, model: torch.nn.Module, prompt: dict[str, torch.Tensor]) -> None:
        """``prompt``: the ``prompt_*`` tensors of :class:`~lpdt.methods.dt.policy.DTPolicy` ``[rows, K*, ...]``."""
        self.model = model
        p_tok, p_mask = model.embed_prompt(prompt)  # [rows, 3K*, E], [rows, 3K*]
        self.p_mask = p_mask.to(torch.long)  # [rows, 3K*]
        self.P = int(p_mask.shape[1])
        self.n_real = self.p_mask.sum(1, keepdim=True)  # [rows, 1]: real prompt tokens before the window
        self.cache = model.backbone.new_cache()
        positions = (self.p_mask.cumsum(1) - 1).clamp(min=0)  # [rows, 3K*]: as the plain path's
        model.backbone.forward_cached(model.embed_drop(p_tok), self.p_mask, positions, self.cache)
        self.window_start: int | None = None
        self.n_traj = 0

    def reset_window(self) -> None:
        """Drop every trajectory token: the cache holds the prompt only."""
        extra = self.cache.get_seq_length() - self.P
        if extra > 0:
            self.cache.crop(-extra)  # a negative count removes that many tokens (every transformers version)
        self.window_start, self.n_traj = None, 0

    def extend(self, tokens: torch.Tensor, window_start: int, first: int) -> torch.Tensor:
        """Run window tokens ``first .. first+L-1`` (``tokens [rows, L, E]``) after the cached ones.

        The caller passes ``first = self.n_traj`` when it continues the cached window (same
        ``window_start``) and ``first = 0`` after :meth:`reset_window`. Returns their hidden
        states ``[rows, L, E]``.
        """
        assert first == self.n_traj and (first == 0 or window_start == self.window_start), "stale KV cache"
        rows, L = tokens.shape[:2]
        upto = first + L
        mask = torch.cat([self.p_mask, self.p_mask.new_ones(rows, upto)], dim=1)  # [rows, 3K* + upto]
        pos = self.n_real + torch.arange(first, upto, device=tokens.device)  # [rows, L]
        h = self.model.backbone.forward_cached(self.model.embed_drop(tokens), mask, pos, self.cache)
        self.window_start, self.n_traj = window_start, upto
        return h

    def padded(self, tokens: torch.Tensor, tok_mask: torch.Tensor) -> torch.Tensor:
        """Recompute left-padded window tokens ``[rows, L, E]`` (mask ``[rows, L]``) after the prompt.

        The window is not kept: the cache is cropped back to the prompt afterwards.
        """
        self.reset_window()
        tok_mask = tok_mask.to(torch.long)
        mask = torch.cat([self.p_mask, tok_mask], dim=1)  # [rows, 3K* + L]
        pos = self.n_real + (tok_mask.cumsum(1) - 1).clamp(min=0)  # [rows, L]
        h = self.model.backbone.forward_cached(self.model.embed_drop(tokens), mask, pos, self.cache)
        self.reset_window()
        return h


def _read(model: torch.nn.Module, h_step: torch.Tensor) -> dict[str, torch.Tensor]:
    """The model's read-outs from one step's token states ``[N, 3, E]`` (unknown slots zero)."""
    return {k: v[:, 0] for k, v in model.heads(h_step[:, None]).items()}  # each [N, ...]


class _FastMixin:
    """Shared machinery of the fast policies: the prompt cache and the window's token embeddings."""

    model: torch.nn.Module
    prompt: dict[str, torch.Tensor]
    states: np.ndarray
    actions: np.ndarray
    rtg: np.ndarray
    K: int
    device: torch.device

    def reset(self, n: int) -> None:
        super().reset(n)  # type: ignore[misc]
        with torch.inference_mode():
            self.kv = PromptKV(self.model, self.prompt)

    def _steps(self, j0: int, j1: int) -> torch.Tensor:
        """Trajectory tokens ``[N, 3(j1−j0+1), E]`` of steps ``j0..j1`` (no padding)."""
        sl = slice(j0, j1 + 1)
        n, L = self.states.shape[0], j1 - j0 + 1
        ts = torch.arange(j0, j1 + 1, device=self.device).expand(n, L)  # [N, L]
        s = torch.from_numpy(self.states[:, sl]).to(self.device)  # [N, L, obs]
        a = torch.from_numpy(self.actions[:, sl]).to(self.device)  # [N, L, act]
        r = torch.from_numpy(self.rtg[:, sl, None]).to(self.device)  # [N, L, 1]
        tok, _ = self.model.traj_embed(s, a, r, ts, torch.ones_like(ts))
        return tok  # [N, 3L, E]

    def _tokens_upto(self, t: int, upto_slot: int) -> torch.Tensor:
        """Hidden states ``[N, 3, E]`` of step t's tokens, run through slot ``upto_slot`` (0, 1, 2).

        Continues the cached window while t < K (only the new tokens run), else recomputes the
        sliding window after the cached prompt. Slots after ``upto_slot`` are zero.
        """
        kv, K = self.kv, self.K
        start = max(0, t - K + 1)
        upto = 3 * (t - start) + upto_slot + 1  # window tokens needed
        if kv.window_start != start or kv.n_traj > upto:
            kv.reset_window()
        first = kv.n_traj
        j0 = start + first // 3
        tok = self._steps(j0, t)[:, first - 3 * (j0 - start): upto - 3 * (j0 - start)]  # [N, upto-first, E]
        h = kv.extend(tok, start, first)  # [N, upto-first, E]
        h_step = h.new_zeros(h.shape[0], 3, h.shape[-1])
        cur = 3 * (t - start)  # index of step t's first token in the window
        lo = max(first, cur)
        h_step[:, lo - cur: upto - cur] = h[:, lo - first:]
        return h_step


def is_fast(policy: object) -> bool:
    """Whether ``policy`` runs the KV-cached path (what an eval file records as ``timing.fast``)."""
    return isinstance(policy, _FastMixin)


class FastDTPolicy(_FastMixin, DTPolicy):
    """:class:`DTPolicy` with the cached prompt and incremental decoding (same actions)."""

    @torch.inference_mode()
    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        self.record(obs, t)
        slot = self.model.TOKEN_ORDER.index("s")  # the DT action is read at s_t
        action = _read(self.model, self._tokens_upto(t, slot))["action"].float().cpu().numpy()  # [N, act]
        self.actions[:, t] = action
        return action


class FastReinformerPolicy(_FastMixin, ReinformerPolicy):
    """:class:`ReinformerPolicy` with the cached prompt; the predicted R_t token extends the cache."""

    @torch.inference_mode()
    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        self.record(obs, t)
        s_slot, r_slot = self.model.TOKEN_ORDER.index("s"), self.model.TOKEN_ORDER.index("R")
        if self.mode == "predicted":
            ret = _read(self.model, self._tokens_upto(t, s_slot))["return"]  # [N] at s_t
            self.rtg[:, t] = ret.float().cpu().numpy()
        action = _read(self.model, self._tokens_upto(t, r_slot))["action"].float().cpu().numpy()  # [N, act]
        self.actions[:, t] = action
        return action


class FastEDTPolicy(_FastMixin, EDTPolicy):
    """:class:`EDTPolicy` after a cached prompt: one padded forward over every searched length, no
    wider than the longest real history, then (predicted mode) the chosen histories."""

    def reset(self, n: int) -> None:
        DTPolicy.reset(self, n)
        H = len(self.lengths)
        with torch.inference_mode():
            self.kv = PromptKV(self.model, self.prompt)  # N rows: the chosen histories
            big = {k: v.repeat_interleave(H, dim=0) for k, v in self.prompt.items()}  # row n*H + j
            self.kv_all = PromptKV(self.model, big)  # N*H rows: every searched length

    def _window(self, t: int, keep: torch.Tensor, kv: PromptKV, upto_slot: int) -> torch.Tensor:
        """Step t's token states ``[rows, 3, E]`` for rows that keep their last ``keep`` steps."""
        W = min(t + 1, self.K)
        start = t - W + 1
        rows = keep.shape[0]
        tok = self._steps(start, t)  # [N, 3W, E]
        rep = rows // tok.shape[0]
        tok = tok.repeat_interleave(rep, dim=0) if rep > 1 else tok  # [rows, 3W, E]
        slot = torch.arange(W, device=self.device)
        step_mask = slot[None, :] >= W - keep.to(self.device)[:, None]  # [rows, W]
        tok_mask = step_mask.repeat_interleave(3, dim=1)  # [rows, 3W]
        upto = 3 * (W - 1) + upto_slot + 1
        h = kv.padded(tok[:, :upto], tok_mask[:, :upto])  # [rows, upto, E]
        h_step = h.new_zeros(rows, 3, h.shape[-1])
        h_step[:, : upto_slot + 1] = h[:, 3 * (W - 1):]
        return h_step

    @torch.inference_mode()
    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        self.record(obs, t)
        n, H = obs.shape[0], len(self.lengths)
        s_slot, r_slot = self.model.TOKEN_ORDER.index("s"), self.model.TOKEN_ORDER.index("R")
        keep_all = torch.as_tensor(self.lengths, device=self.device).repeat(n)  # [N*H], row n*H + j
        slot = s_slot if self.mode == "predicted" else max(s_slot, r_slot)
        out = _read(self.model, self._window(t, keep_all, self.kv_all, slot))
        ret = out["return"].float().reshape(n, H)  # [N, H] max return per length at s_t
        j = best_length(ret)  # [N]: first on ties
        rows = torch.arange(n, device=j.device)
        keep = torch.as_tensor(self.lengths, device=j.device)[j]  # [N]
        self.chosen = keep.cpu().numpy()
        if self.mode == "predicted":
            self.rtg[:, t] = ret[rows, j].cpu().numpy()
            action = _read(self.model, self._window(t, keep, self.kv, r_slot))["action"]  # [N, act]
        else:
            action = out["action"].reshape(n, H, -1)[rows, j]  # [N, act]
        action = action.float().cpu().numpy()
        self.actions[:, t] = action
        return action
