"""AdamW parameter groups (decay / no decay), the sync-free training step, bf16 autocast on CPU."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import lpdt.methods.dt.learner as dtl
import lpdt.train.loop as loop
from lpdt.config import make_config
from lpdt.methods.dt.losses import total_loss
from tests.train.test_loop import tiny_cfg


def _groups(opt: torch.optim.Optimizer, model: torch.nn.Module) -> dict[tuple[str, bool], set[str]]:
    names = {id(p): n for n, p in model.named_parameters()}
    return {(g["name"], g["decay"]): {names[id(p)] for p in g["params"]} for g in opt.param_groups}


def test_scratch_groups_decay_only_matmul_weights(tmp_path, fake_data) -> None:
    cfg = tiny_cfg(tmp_path, "model.reg=classifier", "train.weight_decay=0.1")
    _, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info)
    opt = loop.make_optimizer(model, cfg)
    g = _groups(opt, model)
    decay = g[("new", True)] | g[("lm", True)]  # the scratch transformer is the "lm" side (its own lr)
    flat = g[("new", False)] | g[("lm", False)]
    assert {pg["weight_decay"] for pg in opt.param_groups if pg["decay"]} == {0.1}
    assert {pg["weight_decay"] for pg in opt.param_groups if not pg["decay"]} == {0.0}
    assert decay | flat == {n for n, p in model.named_parameters() if p.requires_grad} and not decay & flat
    # biases, LayerNorms (GPT-2's ln_1/ln_2/ln_f, the trajectory's norm) and timestep embedding tables: no decay
    assert all(n.endswith(".bias") or ".ln_" in n or "norm" in n or "timestep" in n for n in flat), flat
    for must in ("traj_embed.timestep.weight", "prompt_embed.timestep.weight", "traj_embed.norm.weight",
                 "backbone.model.ln_f.weight", "backbone.model.h.0.attn.c_attn.bias", "action_head.bias"):
        assert must in flat, must
    # matmul weights decay: attention and MLP, the linear R/s/a embeddings, heads, regulariser
    for must in ("backbone.model.h.0.attn.c_attn.weight", "backbone.model.h.0.mlp.c_fc.weight",
                 "traj_embed.state.weight", "prompt_embed.ret.weight", "action_head.weight",
                 "prompt_encoder.mlp.2.weight"):
        assert must in decay, must
    assert all(p.ndim >= 2 for n, p in model.named_parameters() if n in decay)


def test_lora_groups(tmp_path, fake_data, lm_dirs) -> None:
    """GPT-2 + LoRA: the LoRA factors decay, the trainable c_attn bias does not; frozen weights are in no group."""
    cfg = tiny_cfg(tmp_path, "model.backbone.kind=pretrained", f"model.backbone.lm={lm_dirs['gpt2']}",
                   "model.backbone.position_embeddings=true", "train.lm_lr=1e-5")
    _, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info)
    g = _groups(loop.make_optimizer(model, cfg), model)
    lm_decay, lm_flat = g[("lm", True)], g[("lm", False)]
    assert lm_decay and all("lora_A" in n or "lora_B" in n for n in lm_decay)
    assert {n for n in model.backbone.state_dict() if "lora_" in n} == {n.removeprefix("backbone.") for n in lm_decay}
    assert lm_flat and all(n.endswith("c_attn.base.bias") for n in lm_flat)
    grouped = set().union(*g.values())
    assert "backbone.model.h.0.attn.c_attn.base.weight" not in grouped  # frozen
    assert "backbone.model.wpe.weight" not in grouped  # frozen with the LM (an embedding table anyway)


def test_llama_lora_groups(tmp_path, fake_data, lm_dirs) -> None:
    cfg = tiny_cfg(tmp_path, "model.backbone.kind=pretrained", f"model.backbone.lm={lm_dirs['llama']}")
    _, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info)
    g = _groups(loop.make_optimizer(model, cfg), model)
    assert g[("lm", True)] and all("lora_" in n for n in g[("lm", True)])
    assert ("lm", False) not in g  # Llama's q/k/v have no biases; its RMSNorms are frozen


def test_fused_adamw_only_on_cuda(tmp_path, fake_data, monkeypatch) -> None:
    cfg = tiny_cfg(tmp_path)
    _, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info)
    assert not loop.make_optimizer(model, cfg).defaults.get("fused")
    seen = {}
    monkeypatch.setattr(torch.Tensor, "is_cuda", property(lambda self: True))
    monkeypatch.setattr(loop.torch.optim, "AdamW", lambda groups, **kw: seen.update(kw))
    loop.make_optimizer(model, cfg)
    assert seen.get("fused") is True


def test_train_step_does_not_sync(tmp_path, fake_data) -> None:
    """The step's results are tensors (converted only at log steps), and they equal total_loss's floats."""
    cfg = tiny_cfg(tmp_path)
    sampler, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info)
    opt = loop.make_optimizer(model, cfg)
    batch = sampler.sample_torch()
    with torch.no_grad():
        torch.manual_seed(0)
        _, ref = total_loss(model(batch), batch, cfg.model)
    torch.manual_seed(0)
    parts, gnorm = dtl.train_step(cfg, model, batch, opt, [p for p in model.parameters() if p.requires_grad],
                                   torch.device("cpu"))
    assert all(torch.is_tensor(v) and v.ndim == 0 and not v.requires_grad for v in parts.values())
    assert torch.is_tensor(gnorm) and float(gnorm) > 0
    assert float(parts["loss"]) == pytest.approx(ref["loss"], rel=1e-6)


def _fixed_batch_losses(tmp_path, amp: str, steps: int = 80, device: str = "cpu") -> list[float]:
    """Loss over ``steps`` train_step calls on one fixed batch (memorising it), under ``train.amp=amp``."""
    cfg = tiny_cfg(tmp_path, f"train.amp={amp}", "train.lr=3e-3", "model.backbone.dropout=0.0",
                   "model.embed_dropout=0.0", f"device={device}")
    sampler, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info).to(device)
    opt = loop.make_optimizer(model, cfg)
    batch = sampler.sample_torch(device)
    trainable = [p for p in model.parameters() if p.requires_grad]
    return [float(dtl.train_step(cfg, model, batch, opt, trainable, torch.device(device))[0]["loss"])
            for _ in range(steps)]


def test_bf16_autocast_on_cpu_is_close_to_fp32_and_trains(tmp_path, fake_data) -> None:
    """train.amp=bf16 works on CPU (so the CUDA default path is not untested code)."""
    fp32 = _fixed_batch_losses(tmp_path, "none")
    bf16 = _fixed_batch_losses(tmp_path, "bf16")
    assert np.isfinite(bf16).all()
    assert bf16[0] == pytest.approx(fp32[0], rel=0.05)  # same init, same batch: bf16 rounding only
    assert bf16[-1] < 0.5 * bf16[0]  # it trains
    assert bf16[-1] == pytest.approx(fp32[-1], rel=0.5, abs=1e-3)


def test_bf16_run_logs_finite_losses(tmp_path, fake_data) -> None:
    run = loop.train(tiny_cfg(tmp_path, "train.amp=bf16"), progress=False)
    losses = [r["loss"] for r in loop.read_metrics(run / "metrics.jsonl") if "loss" in r]
    assert len(losses) == 6 and np.isfinite(losses).all()


def test_bf16_autocast_really_runs_matmuls_in_bf16(tmp_path, fake_data) -> None:
    cfg = make_config(overrides=["train.amp=bf16"])
    ctx = dtl._autocast(cfg, torch.device("cpu"))
    with ctx:
        y = torch.nn.Linear(4, 3)(torch.randn(2, 4))
    assert y.dtype == torch.bfloat16


def test_resuming_a_checkpoint_with_other_optimiser_groups_is_one_clear_error(tmp_path, fake_data) -> None:
    """A run begun before decay / no-decay groups (2 groups) cannot load into 4: one DataError, not a traceback."""
    from lpdt.errors import DataError
    from lpdt.runs.checkpoint import load_training_state, save_checkpoint

    cfg = tiny_cfg(tmp_path)
    _, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info)
    old = torch.optim.AdamW([{"params": model.new_parameters(), "name": "new"},
                             {"params": model.lm_parameters(), "name": "lm"}])
    path = save_checkpoint(tmp_path / "r", 1, model, old)
    with pytest.raises(DataError, match="optimiser parameter groups"):
        load_training_state(path, loop.make_optimizer(model, cfg), None)
