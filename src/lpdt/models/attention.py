"""Attention in float32 inside a CPU's bf16 autocast (``train.amp_attention=fp32``).

Under ``torch.autocast(dtype=bfloat16)`` on a CPU, ``scaled_dot_product_attention`` runs torch's bf16 flash kernel,
whose backward is several times slower than its float32 one (LPDT's SmolLM2 slice at the study's shapes: 100 ms of
a 490 ms step against ~22 ms in float32, measured by ``torch.profiler``; ``benchmarks/attention_precision.py``).
Transformers picks a model's attention function from ``ALL_ATTENTION_FUNCTIONS[config._attn_implementation]`` at
every forward; :func:`install` replaces its ``"sdpa"`` entry (the one every lpdt backbone uses, GPT-2 and the pre-
trained LMs alike) by :func:`sdpa`, which is transformers' own ``sdpa_attention_forward`` unless
:func:`attention_fp32` is active *and* autocast is on for the query's device: then the query, key, value (and a
float mask) go in as float32 with autocast off, and the output comes back in autocast's dtype (what autocast's bf16
attention would have returned; Llama's rotary embedding hands it a float32 query and key and a bf16 value, which
autocast would all run in bf16). Autograd records the float32 op, so its backward runs in float32 too. Nothing
changes outside that context: float32 runs, evaluation, CUDA (where bf16 attention is fast) unless asked. Written
by hand because neither torch nor transformers has a switch for the precision of one op under autocast.
"""

from __future__ import annotations

import contextlib
import contextvars
from collections.abc import Iterator
from typing import Any

import torch

_FP32 = contextvars.ContextVar("lpdt_attention_fp32", default=False)
_installed: Any = None
"""Transformers' own ``sdpa`` function, once :func:`install` has replaced it."""


@contextlib.contextmanager
def attention_fp32(on: bool = True) -> Iterator[None]:
    """Inside: attention runs in float32 where autocast would run it in a lower precision (module docstring)."""
    token = _FP32.set(bool(on))
    try:
        yield
    finally:
        _FP32.reset(token)


def sdpa(module: torch.nn.Module, query: torch.Tensor, key: torch.Tensor, value: torch.Tensor,
         attention_mask: torch.Tensor | None, **kwargs: Any) -> tuple[torch.Tensor, Any]:
    """Transformers' ``sdpa_attention_forward``, in float32 under :func:`attention_fp32` and autocast."""
    dev = query.device.type
    if _FP32.get() and torch.is_autocast_enabled(dev):
        low = torch.get_autocast_dtype(dev)  # what autocast would have returned
        mask = attention_mask.float() if attention_mask is not None and attention_mask.is_floating_point() \
            else attention_mask
        with torch.autocast(dev, enabled=False):
            out, weights = _installed(module, query.float(), key.float(), value.float(), mask, **kwargs)
        return out.to(low), weights
    return _installed(module, query, key, value, attention_mask, **kwargs)


def install() -> None:
    """Make :func:`sdpa` transformers' ``"sdpa"`` attention (idempotent; called when a backbone is built)."""
    global _installed
    from transformers.integrations.sdpa_attention import sdpa_attention_forward
    from transformers.modeling_utils import ALL_ATTENTION_FUNCTIONS

    if _installed is None:
        _installed = sdpa_attention_forward
    ALL_ATTENTION_FUNCTIONS["sdpa"] = sdpa
