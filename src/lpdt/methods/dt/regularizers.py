"""Prompt regularisation (paper §3.3): a head g on the prompt and its two objectives.

g reads the masked mean of the prompt's token embeddings (``[B, E]``; the mean over all tokens in
panxulab/LPDT, the same thing for windows without padding, which are all of a prompt window that fits
its episode). Its shape follows ``model.reg_arch``:

- ``reference`` (panxulab/LPDT's ``classifier_head`` / ``prompt_encoder``): ``Linear(E, h) → ReLU →
  Linear(h, out)`` with ``out`` = the number of training tasks (the classifier: its output is the
  logits) or ``h`` (InfoNCE's embedding); ``h`` = ``model.reg_hidden`` or, when empty, E;
- ``deep`` (lpdt before fidelity round two): ``Linear(E, h) → ReLU → Linear(h, h)``, then for the
  classifier a further ``Linear(h, n_tasks)``.

The *classifier* predicts the training-task id (cross-entropy); *InfoNCE* contrasts prompts of one
task against other tasks' with cosine similarity at temperature τ, in one of two forms
(``model.infonce_pairs``, :func:`infonce_loss`).
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn


class PromptEncoder(nn.Module):
    """g: masked mean of prompt token embeddings ``[B, L, E]`` -> ``Linear → ReLU → Linear`` -> ``[B, out_dim]``."""

    def __init__(self, embed_dim: int, hidden: int = 128, out_dim: int | None = None) -> None:
        super().__init__()
        self.mlp = nn.Sequential(nn.Linear(embed_dim, hidden), nn.ReLU(), nn.Linear(hidden, out_dim or hidden))

    def forward(self, tokens: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        # tokens [B, L, E], mask [B, L] (1 = real token) -> [B, out_dim]
        m = mask.to(tokens.dtype).unsqueeze(-1)  # [B, L, 1]
        pooled = (tokens * m).sum(1) / m.sum(1).clamp_min(1.0)  # [B, E]
        return self.mlp(pooled)


def classifier_loss(logits: torch.Tensor, task_index: torch.Tensor) -> torch.Tensor:
    """Mean cross-entropy of task-id logits ``[B, n_tasks]`` against labels ``[B]``."""
    return F.cross_entropy(logits, task_index)


def first_row_per_task(task_index: torch.Tensor) -> torch.Tensor:
    """Index of the first row of every distinct task in ``task_index [B]``, in order of first appearance."""
    B = len(task_index)
    order = torch.arange(B, device=task_index.device)
    same = task_index[:, None] == task_index[None, :]  # [B, B]
    earlier = same & (order[None, :] < order[:, None])  # [B, B]: j < i of the same task
    return order[~earlier.any(1)]  # rows with no earlier row of their task


def infonce_loss(
    z: torch.Tensor, z_pos: torch.Tensor, task_index: torch.Tensor, temperature: float, pairs: str = "per_task"
) -> torch.Tensor:
    """InfoNCE over prompt embeddings ``z``, ``z_pos`` ``[B, D]`` (two independently drawn prompts of
    each row's task), cosine similarity / τ.

    - ``per_task`` (panxulab/LPDT's ``seq_trainer.py``, the ``info_nce`` package's ``InfoNCE()``): one
      query per task (its first row's ``z``) and one key (the same row's ``z_pos``; upstream takes the
      prompt of the task's second sequence, an independent draw from the same prompts); the negatives of a
      query are the other tasks' keys. Cross-entropy over ``n_tasks`` rows of ``n_tasks`` logits.
    - ``all``: every row is a query with ``z_pos`` of its own row as the key and every other-task row's
      ``z_pos`` as negatives; other rows of the same task are masked out.

    With cosine similarity the loss is bounded below by ln(1 + N e^(-2/τ)) for N negatives per query
    (reached at perfect separation); ``per_task`` with 2 tasks: ln(1 + e^(-20)) ≈ 2e-9 at τ = 0.1.
    """
    if pairs == "per_task":
        rows = first_row_per_task(task_index)  # [n_tasks]
        if len(rows) < 2:
            raise ValueError("InfoNCE (infonce_pairs=per_task) needs at least 2 training tasks in the batch")
        q = F.normalize(z[rows], dim=-1)  # [n, D]
        k = F.normalize(z_pos[rows], dim=-1)  # [n, D]
        logits = q @ k.T / temperature  # [n, n]: diagonal = positive pairs
        return F.cross_entropy(logits, torch.arange(len(rows), device=z.device))
    if pairs != "all":
        raise ValueError(f"infonce pairs {pairs!r} must be per_task or all")
    zi = F.normalize(z, dim=-1)  # [B, D]
    zp = F.normalize(z_pos, dim=-1)  # [B, D]
    logits = zi @ zp.T / temperature  # [B, B] cosine similarities / τ
    same = task_index[:, None] == task_index[None, :]  # [B, B]
    eye = torch.eye(len(z), dtype=torch.bool, device=z.device)
    logits = logits.masked_fill(same & ~eye, float("-inf"))
    target = torch.arange(len(z), device=z.device)
    return F.cross_entropy(logits, target)
