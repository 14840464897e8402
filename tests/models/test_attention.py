"""Attention in float32 inside bf16 autocast (``lpdt.models.attention``, ``train.amp_attention=fp32``)."""

from __future__ import annotations

import os

os.environ["HF_HUB_OFFLINE"] = "1"

from pathlib import Path

import numpy as np
import pytest
import torch

import lpdt.train.loop as loop
from lpdt.config import make_config
from lpdt.methods.dt import learner as dtl
from lpdt.models import attention
from lpdt.models.backbones import BackboneConfig, build_backbone
from lpdt.runs import config_hash
from tests.train.test_loop import tiny_cfg


def _spy(monkeypatch):
    """Record the dtypes of the query, key and value every SDPA call receives, and autocast's state."""
    import transformers.integrations.sdpa_attention as sa

    seen = []
    real = sa.torch.nn.functional.scaled_dot_product_attention

    def spy(q, k, v, *a, **kw):
        seen.append((q.dtype, k.dtype, v.dtype, torch.is_autocast_enabled("cpu")))
        return real(q, k, v, *a, **kw)

    monkeypatch.setattr(sa.torch.nn.functional, "scaled_dot_product_attention", spy)
    return seen


@pytest.mark.parametrize("arch", ["scratch", "llama"])
def test_attention_runs_in_float32_only_inside_bf16_autocast_and_the_context(lm_dirs, monkeypatch, arch) -> None:
    """Under bf16 autocast the backbone's attention gets bf16 inputs, or float32 ones (autocast off) inside
    attention_fp32(); its output keeps the autocast dtype; without autocast the context changes nothing, bit
    for bit (float32 runs and evaluation are untouched)."""
    cfg = BackboneConfig(kind="scratch", n_layer=2, n_head=3, hidden=24) if arch == "scratch" else \
        BackboneConfig(kind="pretrained", lm=str(lm_dirs["llama"]))
    bb = build_backbone(cfg).eval()
    width = 24
    x, mask = torch.randn(2, 7, width, generator=torch.Generator().manual_seed(0)), torch.ones(2, 7, dtype=torch.long)
    seen = _spy(monkeypatch)
    with torch.no_grad():
        plain = bb(x, mask)
        with attention.attention_fp32():
            same = bb(x, mask)
        assert torch.equal(plain, same) and all(s[:3] == (torch.float32,) * 3 for s in seen)
        seen.clear()
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = bb(x, mask)
        assert seen and all(s[3] for s in seen)  # autocast on: SDPA runs in bf16 (Llama's q, k come in float32)
        assert any(torch.bfloat16 in s[:3] for s in seen)
        seen.clear()
        with torch.autocast("cpu", dtype=torch.bfloat16), attention.attention_fp32():
            mixed = bb(x, mask)
        assert seen and all(s == (torch.float32, torch.float32, torch.float32, False) for s in seen)
    assert mixed.dtype == low.dtype
    assert (mixed.float() - low.float()).abs().max() > 0  # it did change the computation
    # and stays a bf16 forward of the same network (the rest of the step's rounding dominates the difference)
    torch.testing.assert_close(mixed.float(), plain, rtol=0.05, atol=0.05)


def test_the_train_step_reads_train_amp_attention(tmp_path, fake_data, monkeypatch) -> None:
    """train_step's forward runs inside attention_fp32 exactly when train.amp_attention=fp32; the bf16 losses of
    both settings stay close to float32's and train."""
    seen = _spy(monkeypatch)
    losses = {}
    for attn in ("autocast", "fp32"):
        cfg = tiny_cfg(tmp_path, "train.amp=bf16", f"train.amp_attention={attn}", "train.lr=3e-3",
                       "model.backbone.dropout=0.0", "model.embed_dropout=0.0")
        sampler, info = loop.make_sampler(cfg)
        model = loop.build_model(cfg, info)
        opt = loop.make_optimizer(model, cfg)
        batch = sampler.sample_torch()
        trainable = [p for p in model.parameters() if p.requires_grad]
        seen.clear()
        losses[attn] = [float(dtl.train_step(cfg, model, batch, opt, trainable, torch.device("cpu"))[0]["loss"])
                        for _ in range(80)]
        want = torch.float32 if attn == "fp32" else torch.bfloat16
        assert seen and all(s[0] == want for s in seen)
    a, f = np.array(losses["autocast"]), np.array(losses["fp32"])
    assert f[0] == pytest.approx(a[0], rel=0.02) and f[-1] < 0.5 * f[0]


def test_the_option_renames_no_run_at_its_default() -> None:
    """``autocast`` is what every run before the option did: its hash leaves the key out."""
    base = make_config()
    assert base.train.amp_attention == "autocast"
    assert config_hash(make_config(overrides=["train.amp_attention=autocast"])) == config_hash(base)
    assert config_hash(make_config(overrides=["train.amp_attention=fp32"])) != config_hash(base)


def test_install_is_idempotent_and_keeps_transformers_function() -> None:
    from transformers.integrations.sdpa_attention import sdpa_attention_forward
    from transformers.modeling_utils import ALL_ATTENTION_FUNCTIONS

    attention.install()
    attention.install()
    assert ALL_ATTENTION_FUNCTIONS["sdpa"] is attention.sdpa and attention._installed is sdpa_attention_forward
    assert Path(attention.__file__).name == "attention.py"
