"""Training objectives: action regression plus the prompt regulariser (paper eq. 3-4).

``L = L_PDT + λ L_φ``. ``L_PDT`` is the squared action error averaged over the
real (unpadded) steps *and* the action dimensions — the convention of
Prompt-DT's code, with which the paper's λ = 0.1 was tuned (the paper's
formula sums over action dimensions, which only rescales the loss by act_dim).
Reinformer and EDT add ``η L_return`` (paper eq. 11-12): the expectile loss of the
return predicted at each state token against that step's return-to-go.
"""

from __future__ import annotations

import torch

from lpdt.config import ModelConfig
from lpdt.methods.dt.regularizers import classifier_loss, infonce_loss


def masked_action_mse(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
    """Mean squared error over real steps: pred/target ``[B, K, act]``, mask ``[B, K]``."""
    m = mask.to(pred.dtype).unsqueeze(-1)  # [B, K, 1]
    return ((pred - target) ** 2 * m).sum() / (m.sum() * pred.shape[-1]).clamp_min(1.0)


def expectile_loss(pred: torch.Tensor, target: torch.Tensor, mask: torch.Tensor, m: float) -> torch.Tensor:
    """Mean over real steps of ``|m - 1(Δ < 0)| · Δ²``, ``Δ = target - pred``; all ``[B, K]``.

    With m > 0.5 under-estimates (Δ > 0) cost more than over-estimates, so the minimiser is an
    upper expectile of the return: the maximum return reachable, not the average one.
    """
    delta = target - pred  # [B, K]
    weight = torch.abs(m - (delta < 0).to(pred.dtype))  # [B, K]: m where Δ >= 0, 1 - m where Δ < 0
    msk = mask.to(pred.dtype)
    return (weight * delta**2 * msk).sum() / msk.sum().clamp_min(1.0)


def total_loss(
    out: dict[str, torch.Tensor], batch: dict[str, torch.Tensor], cfg: ModelConfig, as_tensors: bool = False
) -> tuple[torch.Tensor, dict[str, float]]:
    """The training loss and its parts (for logging): floats, or with ``as_tensors`` detached 0-d
    tensors (no host-device sync; the training loop converts them only when it logs)."""
    value = (lambda x: x.detach()) if as_tensors else (lambda x: float(x.detach()))
    action = masked_action_mse(out["action"], batch["actions"], batch["mask"])
    loss = action
    parts = {"action_mse": value(action)}
    if "return" in out:  # Reinformer / EDT: R_t predicted at s_t, target R_t of the same step
        ret = expectile_loss(out["return"], batch["rtg"][..., 0], batch["mask"], cfg.expectile)
        loss = loss + cfg.return_weight * ret
        parts["return_loss"] = value(ret)
    if cfg.reg == "classifier":
        reg = classifier_loss(out["task_logits"], batch["task_index"])
    elif cfg.reg == "infonce":
        reg = infonce_loss(out["z"], out["z_pos"], batch["task_index"], cfg.infonce_temperature, cfg.infonce_pairs)
    else:
        reg = None
    if reg is not None:
        loss = loss + cfg.reg_weight * reg
        parts[f"{cfg.reg}_loss"] = value(reg)
    parts["loss"] = value(loss)
    return loss, parts
