"""Training objectives: action regression plus the prompt regulariser (paper eq. 3-4).

``L = L_PDT + λ L_φ``. ``L_PDT`` is the squared action error averaged over the
real (unpadded) steps *and* the action dimensions — the convention of
Prompt-DT's code, with which the paper's λ = 0.1 was tuned (the paper's
formula sums over action dimensions, which only rescales the loss by act_dim).
"""

from __future__ import annotations

import torch

from lpdt.config import ModelConfig
from lpdt.models.regularizers import classifier_loss, infonce_loss


def masked_action_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over real steps: pred/target ``[B, K, act]``, mask ``[B, K]``."""
    m = mask.to(pred.dtype).unsqueeze(-1)  # [B, K, 1]
    return ((pred - target) ** 2 * m).sum() / (m.sum() * pred.shape[-1]).clamp_min(1.0)


def total_loss(
    out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor], cfg: ModelConfig
) -> tuple[torch.Tensor, dict[str, float]]:
    """The training loss and its parts (for logging)."""
    action = masked_action_mse(out["action"], batch["actions"], batch["mask"])
    loss = action
    parts = {"action_mse": float(action.detach())}
    if cfg.reg == "classifier":
        reg = classifier_loss(out["task_logits"], batch["task_index"])
    elif cfg.reg == "infonce":
        reg = infonce_loss(out["z"], out["z_pos"], batch["task_index"], cfg.infonce_temperature)
    else:
        reg = None
    if reg is not None:
        loss = loss + cfg.reg_weight * reg
        parts[f"{cfg.reg}_loss"] = float(reg.detach())
    parts["loss"] = float(loss.detach())
    return loss, parts
