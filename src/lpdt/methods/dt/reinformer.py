"""Prompt-Reinformer / LPDT-Rein (paper §3.4, eq. 10-12; Zhuang et al. 2024).

Tokens are (s, R, a) per step, for the prompt as for the trajectory (paper eq. 10)::

    s*_1 R*_1 a*_1 ... s*_K* R*_K* a*_K* | s_1 R_1 a_1 ... s_K R_K a_K

Read-outs (causal attention, so a token sees itself and everything before it):

- the **return** R̂_t is predicted at the state token s_t — it sees the prompt, the
  history and s_t, never R_t. It is trained with the expectile loss (m = 0.99:
  over-estimation is cheap, so R̂_t tracks the *maximum* return reachable from s_t).
  The target is R_t, the return-to-go of the *same* step (the reference code shifted
  it by one step; we do not);
- the **action** a_t is read at the return token R_t — it sees s_t and R_t.

At inference the policy predicts R̂_t first, writes it into the sequence at step t and
then reads the action from that return token in a second forward
(``eval/policies.py``; ``eval.rein_inference=target`` gives the DT-style fixed target).

Action loss: squared error like every lpdt model (Reinformer's own code maximises a
tanh-Gaussian log-likelihood plus an entropy bonus). We keep MSE so that Prompt-DT,
Prompt-Rein and EDT differ only in what the comparison is about — tokens, the return
head and inference — and share λ, η and the regulariser tuning.
"""

from __future__ import annotations

import torch
from torch import nn

from lpdt.config import ModelConfig
from lpdt.methods.dt.prompt_dt import PromptDT


class PromptReinformer(PromptDT):
    """Prompt-Reinformer: Prompt-DT's embeddings, backbone and regulariser with (s, R, a)
    tokens, a return head at the state token and the action head at the return token."""

    TOKEN_ORDER = "sRa"
    """Token order within a step (state, return, action)."""

    def __init__(
        self, cfg: ModelConfig, obs_dim: int, act_dim: int, max_timestep: int,
        n_train_tasks: int, action_high: torch.Tensor | None = None, action_low: torch.Tensor | None = None,
    ) -> None:
        super().__init__(cfg, obs_dim, act_dim, max_timestep, n_train_tasks, action_high, action_low)
        self.return_head = nn.Linear(self.embed_dim, 1)

    def heads(self, h: torch.Tensor) -> dict[str, torch.Tensor]:
        """Returns ``[B, K]`` read at s_t and actions ``[B, K, act]`` read at R_t (h: ``[B, K, 3, E]``, s R a)."""
        ret = self.return_head(h[:, :, 0]).squeeze(-1)  # [B, K] at the state token: sees s_t, not R_t
        action = self.squash(self.action_head(h[:, :, 1]))  # [B, K, act] at the return token
        return {"action": action, "return": ret}
