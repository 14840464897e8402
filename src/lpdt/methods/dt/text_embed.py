"""Text-Embedding ablation (paper §4.4, Table 4): a frozen pre-trained LM embeds the prompt.

Prompt-DT-Text-Embedding / Prompt-DT-Rein-Text-Embedding ask whether LPDT's gain comes
only from better *prompt representations*. Here the prompt tokens — (R, s, a) for DT,
(s, R, a) for Reinformer/EDT, embedded by their own linear layers at the LM's width —
go through a **frozen** pre-trained LM; its last hidden states, projected to the
policy's width, replace the prompt token embeddings of a freshly initialised policy
whose own backbone trains as usual (``model.prompt_embed=text`` with a scratch
``model.backbone``: the paper's setting).

Choices the paper leaves open:

- RL tokens are not text, so something must map them into the LM: the linear step
  embeddings in front of the LM and the projection behind it *train*; gradients flow
  through the frozen LM into them. Only the LM's own weights stay fixed.
- The LM runs in eval mode (no dropout) even while the policy trains: it is a fixed
  feature extractor.
- Its weights are not stored in checkpoints (rebuilt from ``model.text_lm`` like a
  frozen backbone; the key prefix ``prompt_embed.lm.`` is in checkpoint's rebuilt set).
"""

from __future__ import annotations

import torch
from torch import nn

from lpdt.config import BackboneConfig, ModelConfig
from lpdt.models.backbones import Backbone


def text_lm_config(cfg: ModelConfig) -> BackboneConfig:
    """The frozen, pre-trained LM of ``prompt_embed=text``."""
    return BackboneConfig(
        kind="pretrained", lm=cfg.text_lm, n_layers_keep=cfg.text_lm_layers, init="pretrained", finetune="frozen"
    )


class TextPromptEmbedding(nn.Module):
    """Prompt steps -> step tokens at the LM width -> frozen LM -> projection to the policy width."""

    def __init__(self, lm: Backbone, steps: nn.Module, embed_dim: int) -> None:
        """``lm``: a frozen backbone; ``steps``: a StepEmbedding whose width is ``lm.hidden_size``."""
        super().__init__()
        self.lm = lm.requires_grad_(False)
        self.steps = steps
        self.in_ln = nn.LayerNorm(lm.hidden_size)
        self.proj = nn.Linear(lm.hidden_size, embed_dim)

    def train(self, mode: bool = True) -> TextPromptEmbedding:
        """Train the new layers; the frozen LM always stays in eval mode (no dropout)."""
        super().train(mode)
        self.lm.eval()
        return self

    def forward(
        self, states: torch.Tensor, actions: torch.Tensor, rtg: torch.Tensor, timesteps: torch.Tensor,
        mask: torch.Tensor,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Prompt tokens ``[B, 3K*, embed_dim]`` and their mask ``[B, 3K*]``."""
        tok, tok_mask = self.steps(states, actions, rtg, timesteps, mask)  # [B, 3K*, H_lm], [B, 3K*]
        h = self.lm(self.in_ln(tok), tok_mask)  # [B, 3K*, H_lm]
        return self.proj(h), tok_mask  # [B, 3K*, embed_dim]
