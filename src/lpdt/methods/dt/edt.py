"""Prompt-EDT / LPDT-EDT: Elastic Decision Transformer with a prompt (paper §4.4, Table 5;
Wu et al. 2023).

EDT's idea: a shorter history can be better — after a poor start the model should
"forget" it and stitch onto a better trajectory. EDT estimates the maximum return
achievable from the current state given the last h steps, R̃(h), trained with
expectile regression (m = 0.99) on the return-to-go at each state token; at
inference it evaluates several history lengths h, keeps the one with the highest
R̃(h), and acts from that truncated history.

Here: tokens (s, R, a) per step (EDT's order, as Reinformer's), the max return is
predicted at the state token s_t, the action at the return token R_t — the network is
:class:`PromptReinformer`'s, with the same loss (action MSE + η·expectile + λ·reg).
What EDT adds lives at inference (``eval/policies.py: EDTPolicy``): per env step,
every searched length of every env goes through **one** forward (stacked in the batch
dimension, :func:`expand_lengths`); the best length per env is :func:`best_length`;
a second forward (the chosen truncated history, its predicted R̃ written at step t)
gives the action. With ``eval.rein_inference=target`` the action is read from the
first forward at the DT-style target return (one forward per step).

Simplified relative to the EDT paper, and why:

- no return discretisation / return-distribution head and no "expert return"
  sampling (MGDT's exp(κR)-weighted sampling): the upper-expectile estimate R̃ is both
  the length-selection score and the return the action is conditioned on, as in
  Reinformer — one return head, comparable across the variants;
- no state or reward prediction heads (EDT's auxiliary losses): lpdt's other models
  have none, and the comparison of the paper is about the sequence model's use of
  returns and history;
- searched lengths are K, K−s, K−2s, … ≥ 1 (``eval.edt_length_step``) or an explicit
  set (``eval.edt_lengths``); ties go to the longer history.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from lpdt.errors import ConfigError
from lpdt.methods.dt.reinformer import PromptReinformer


class PromptEDT(PromptReinformer):
    """EDT's network: Reinformer's tokens and heads (the return head estimates the max return)."""


def history_lengths(context_len: int, lengths: Sequence[int] = (), step: int = 2) -> list[int]:
    """History lengths EDT searches, longest first (ties in :func:`best_length` go to the first).

    ``lengths`` (``eval.edt_lengths``) if given, else K, K−step, … ≥ 1 (``eval.edt_length_step``).
    """
    K = context_len
    if lengths:
        if any(not 1 <= h <= K for h in lengths):
            raise ConfigError(f"eval.edt_lengths {list(lengths)}: each must lie in 1..model.context_len={K}")
        return sorted(set(lengths), reverse=True)
    if step < 1:
        raise ConfigError(f"eval.edt_length_step={step} must be >= 1")
    return list(range(K, 0, -step))


def truncate_history(batch: dict[str, torch.Tensor], keep: torch.Tensor) -> dict[str, torch.Tensor]:
    """Keep only the last ``keep[i]`` trajectory steps of row i; older slots become padding (zeros).

    The prompt is untouched. ``keep`` is ``[B]``; the window is left-padded, so the newest
    step is always the last slot.
    """
    K = batch["states"].shape[1]
    slot = torch.arange(K, device=batch["mask"].device)  # [K]
    recent = slot[None, :] >= K - keep.to(slot.device)[:, None]  # [B, K]
    mask = batch["mask"] * recent  # [B, K]
    out = dict(batch)
    out["mask"] = mask
    m = mask.to(batch["states"].dtype).unsqueeze(-1)  # [B, K, 1]
    for key in ("states", "actions", "rtg"):
        out[key] = batch[key] * m  # [B, K, d]
    out["timesteps"] = batch["timesteps"] * mask  # [B, K]
    return out


def expand_lengths(batch: dict[str, torch.Tensor], lengths: Sequence[int]) -> dict[str, torch.Tensor]:
    """Every row once per history length, stacked in the batch dimension.

    Row ``n * H + j`` of the result is row n truncated to its last ``lengths[j]`` steps.
    """
    H = len(lengths)
    n = batch["states"].shape[0]
    big = {k: v.repeat_interleave(H, dim=0) for k, v in batch.items()}  # each [N*H, ...]
    keep = torch.as_tensor(list(lengths), dtype=torch.long).repeat(n)  # [N*H]
    return truncate_history(big, keep)


def best_length(returns: torch.Tensor) -> torch.Tensor:
    """Index of the highest predicted return per row of ``returns [N, H]`` (first on ties) -> ``[N]``."""
    return torch.argmax(returns, dim=1)
