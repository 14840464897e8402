"""Prompt regularisation (paper §3.3): a prompt encoder g and its two objectives.

``z = g(prompt)``: the masked mean of the prompt's token embeddings through a
2-layer MLP. The *classifier* predicts the training-task id from z
(cross-entropy); *InfoNCE* treats two independently drawn prompts of one task
as a positive pair and the other tasks' prompts in the batch as negatives,
with cosine similarity and temperature τ.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class PromptEncoder(nn.Module):
    """g: masked mean of prompt token embeddings -> 2-layer MLP (ReLU)."""

    def __init__(self, embed_dim: int, hidden: int = 128) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(embed_dim, hidden), nn.ReLU(), nn.Linear(hidden, hidden))

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        # tokens [B, L, E], mask [B, L] (1 = real token) -> z [B, hidden]
        m = mask.to(tokens.dtype).unsqueeze(-1)  # [B, L, 1]
        pooled = (tokens * m).sum(1) / m.sum(1).clamp_min(1.0)  # [B, E]
        return self.mlp(pooled)


def classifier_loss(logits: torch.Tensor, task_index: torch.Tensor) -> torch.Tensor:
    """Mean cross-entropy of task-id logits ``[B, n_tasks]`` against labels ``[B]``."""
    return F.cross_entropy(logits, task_index)


def infonce_loss(z: torch.Tensor, z_pos: torch.Tensor, task_index: torch.Tensor, temperature: float) -> torch.Tensor:
    """InfoNCE over a batch of prompt embeddings.

    For sample i the positive is ``z_pos[i]`` (another prompt of the same task) and the
    negatives are ``z_pos[j]`` of every j whose task differs from i's. Prompts of the
    same task at other positions of the batch are neither positive nor negative (they
    are masked out), since a batch holds several sequences per task.
    """
    zi = F.normalize(z, dim=-1)  # [B, D]
    zp = F.normalize(z_pos, dim=-1)  # [B, D]
    logits = zi @ zp.T / temperature  # [B, B] cosine similarities / τ
    same = task_index[:, None] == task_index[None, :]  # [B, B]
    eye = torch.eye(len(z), dtype=torch.bool, device=z.device)
    logits = logits.masked_fill(same & ~eye, float("-inf"))
    target = torch.arange(len(z), device=z.device)
    return F.cross_entropy(logits, target)
