"""LoRA on GPT-2's fused q|k|v projection with independent factors per slice (paper eq. 6).

GPT-2 computes queries, keys and values with one ``Conv1D`` ``c_attn`` (weight ``[d, 3d]``).
peft's LoRA treats that layer as one matrix: a single rank-r update shared by q, k and v,
and the bias stays frozen. The paper reparameterises each of ``W_q, W_k, W_v`` with its own
``A, B`` (eq. 6), and its code (loralib's ``MergedLinear(..., enable_lora=[True, True, True])``
with ``mark_only_lora_as_trainable(bias="lora_only")``) also trains the ``c_attn`` bias.
:class:`FusedQKVLoRA` does exactly that; it is written by hand because peft has no per-slice
LoRA for fused layers. Llama/Qwen keep peft: their q, k, v are separate layers already.

Per layer, with d the width and r the rank: 3·r·d (A) + 3·d·r (B) + 3d (bias) trainable
values; GPT-2 (12 layers, d = 768) at r = 16 gives 12 × (36,864 + 36,864 + 2,304) = 912,384,
the paper's "0.91M" (Table 7).
"""

from __future__ import annotations

import math

import torch
from torch import Tensor, nn


class FusedQKVLoRA(nn.Module):
    """``base(x) + (α/r) · [B_q A_q x | B_k A_k x | B_v A_v x]`` around a frozen fused Conv1D.

    ``A_i`` starts kaiming-uniform (as loralib and peft), ``B_i`` at zero, so the wrapped layer
    equals ``base`` at initialisation. The dropout acts on the LoRA branch's input only.
    """

    def __init__(
        self, base: nn.Module, r: int, alpha: float, dropout: float, train_bias: bool = True, n_splits: int = 3
    ) -> None:
        """``base``: a transformers ``Conv1D`` (``weight [in, out]``, ``bias [out]``), out = n_splits · d."""
        super().__init__()
        d_in, d_out = base.weight.shape
        if d_out % n_splits:
            raise ValueError(f"fused layer width {d_out} is not divisible into {n_splits} slices")
        self.base = base
        self.base.weight.requires_grad_(False)
        self.base.bias.requires_grad_(bool(train_bias))
        self.r, self.scaling, self.n_splits = int(r), float(alpha) / int(r), n_splits
        self.lora_A = nn.Parameter(torch.empty(n_splits, r, d_in, dtype=base.weight.dtype))  # [3, r, in]
        self.lora_B = nn.Parameter(torch.zeros(n_splits, d_out // n_splits, r, dtype=base.weight.dtype))  # [3, d, r]
        for i in range(n_splits):
            nn.init.kaiming_uniform_(self.lora_A.data[i], a=math.sqrt(5))
        self.lora_dropout = nn.Dropout(dropout) if dropout > 0 else nn.Identity()

    def forward(self, x: Tensor) -> Tensor:
        """``x [..., in]`` -> ``[..., 3d]``."""
        low = torch.einsum("...i,sri->...sr", self.lora_dropout(x), self.lora_A)  # [..., 3, r]
        up = torch.einsum("...sr,sor->...so", low, self.lora_B)  # [..., 3, d]
        return self.base(x) + up.flatten(-2) * self.scaling  # [..., 3d]

    def delta_weight(self) -> Tensor:
        """The LoRA update as a Conv1D weight ``[in, 3d]`` (for tests and merging)."""
        per = torch.einsum("sor,sri->soi", self.lora_B, self.lora_A)  # [3, d, in]
        return per.reshape(-1, per.shape[-1]).T * self.scaling  # [in, 3d]


def inject_fused_qkv_lora(model: nn.Module, r: int, alpha: float, dropout: float, train_bias: bool) -> int:
    """Wrap every GPT-2 ``attn.c_attn`` of ``model`` in :class:`FusedQKVLoRA`; returns how many."""
    targets = [(name, mod) for name, mod in model.named_modules() if name.endswith("attn.c_attn")]
    for name, mod in targets:
        parent = model.get_submodule(name.rsplit(".", 1)[0])
        parent.c_attn = FusedQKVLoRA(mod, r, alpha, dropout, train_bias)
    return len(targets)
