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
from lpdt.models.backbones import build_backbone
from lpdt.models.prompt_dt import StepEmbedding, prompt_embedding
from lpdt.models.regularizers import PromptEncoder

TOKEN_ORDER = "sRa"
"""Token order within a step (state, return, action)."""


class PromptReinformer(nn.Module):
    """Prompt-Reinformer with a pluggable backbone and an optional prompt regulariser."""

    def __init__(
        self, cfg: ModelConfig, obs_dim: int, act_dim: int, max_timestep: int,
        n_train_tasks: int, action_high: torch.Tensor | None = None,
    ) -> None:
        super().__init__()
        self.cfg = cfg
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.backbone = build_backbone(cfg.backbone)
        E = self.backbone.hidden_size
        self.embed_dim = E
        self.traj_embed = StepEmbedding(obs_dim, act_dim, E, max_timestep, TOKEN_ORDER)
        self.prompt_embed = prompt_embedding(cfg, obs_dim, act_dim, E, max_timestep, TOKEN_ORDER)
        self.embed_ln = nn.LayerNorm(E)
        self.embed_drop = nn.Dropout(cfg.embed_dropout)
        self.return_head = nn.Linear(E, 1)
        self.action_head = nn.Linear(E, act_dim)
        high = torch.ones(act_dim) if action_high is None else torch.as_tensor(action_high, dtype=torch.float32)
        self.register_buffer("action_high", high.clone(), persistent=True)
        self.prompt_encoder: PromptEncoder | None = None
        self.classifier: nn.Linear | None = None
        if cfg.reg != "none":
            self.prompt_encoder = PromptEncoder(E, cfg.reg_hidden)
            if cfg.reg == "classifier":
                self.classifier = nn.Linear(cfg.reg_hidden, n_train_tasks)

    # ------------------------------------------------------------------ parameters
    def lm_parameters(self) -> list[nn.Parameter]:
        """Trainable parameters of the language-model side (LoRA or the whole backbone)."""
        return [p for p in self.backbone.lm_parameters() if p.requires_grad]

    def new_parameters(self) -> list[nn.Parameter]:
        """Trainable parameters outside the backbone: embeddings, heads, regulariser."""
        lm = {id(p) for p in self.backbone.parameters()}
        return [p for p in self.parameters() if p.requires_grad and id(p) not in lm]

    # ------------------------------------------------------------------ forward
    def embed_prompt(
        self, batch: dict[str, torch.Tensor], prefix: str = "prompt_"
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Prompt tokens ``[B, 3K*, E]`` (order s, R, a) and mask ``[B, 3K*]`` (before layer norm)."""
        return self.prompt_embed(
            batch[f"{prefix}states"], batch[f"{prefix}actions"], batch[f"{prefix}rtg"],
            batch[f"{prefix}timesteps"], batch[f"{prefix}mask"],
        )

    def forward(self, batch: dict[str, torch.Tensor], with_reg: bool = True) -> dict[str, torch.Tensor]:
        """Predicted returns ``[B, K]`` (at s_t), actions ``[B, K, act]`` (at R_t), regulariser outputs."""
        p_tok, p_mask = self.embed_prompt(batch)  # [B, 3K*, E], [B, 3K*]
        t_tok, t_mask = self.traj_embed(
            batch["states"], batch["actions"], batch["rtg"], batch["timesteps"], batch["mask"]
        )  # [B, 3K, E], [B, 3K]
        x = torch.cat([p_tok, t_tok], dim=1)  # [B, 3(K*+K), E]
        attn = torch.cat([p_mask, t_mask], dim=1)  # [B, 3(K*+K)]
        h = self.backbone(self.embed_drop(self.embed_ln(x)), attn)  # [B, 3(K*+K), E]
        B, K = batch["states"].shape[:2]
        h = h[:, p_tok.shape[1]:].reshape(B, K, 3, self.embed_dim)  # [B, K, 3, E] tokens s, R, a
        ret = self.return_head(h[:, :, 0]).squeeze(-1)  # [B, K] read at the state token
        action = torch.tanh(self.action_head(h[:, :, 1])) * self.action_high  # [B, K, act] at the return token
        out = {"action": action, "return": ret}
        if with_reg and self.prompt_encoder is not None:
            out["z"] = self.prompt_encoder(p_tok, p_mask)  # [B, reg_hidden]
            if self.classifier is not None:
                out["task_logits"] = self.classifier(out["z"])  # [B, n_train_tasks]
            elif "prompt2_states" in batch:
                p2_tok, p2_mask = self.embed_prompt(batch, "prompt2_")
                out["z_pos"] = self.prompt_encoder(p2_tok, p2_mask)  # [B, reg_hidden]
        return out
