"""LPDT end to end through the training code: pre-trained backbones + LoRA + regularisers."""

import pytest
import torch
from safetensors.torch import load_file

import lpdt.train.loop as loop
from lpdt.methods.dt.losses import total_loss
from lpdt.runs import load_run
from lpdt.runs.checkpoint import find_checkpoint
from tests.train.test_loop import assert_timestep_rows_trained, tiny_cfg


def lpdt_cfg(tmp_path, lm_dirs, arch, finetune, reg, *extra):
    return tiny_cfg(tmp_path, "model.backbone.kind=pretrained", f"model.backbone.lm={lm_dirs[arch]}",
                    f"model.backbone.finetune={finetune}", f"model.reg={reg}", "train.lr=1e-2",
                    "model.backbone.lora_dropout=0.0", *extra)


@pytest.mark.parametrize("arch", ["gpt2", "llama"])
@pytest.mark.parametrize("finetune,reg", [("lora", "classifier"), ("lora", "infonce"), ("full", "none"),
                                          ("frozen", "classifier")])
def test_one_step_trains_exactly_the_trainable_set(tmp_path, fake_data, lm_dirs, arch, finetune, reg):
    cfg = lpdt_cfg(tmp_path, lm_dirs, arch, finetune, reg)
    sampler, info = loop.make_sampler(cfg)
    model = loop.build_model(cfg, info)
    trainable = {n for n, p in model.named_parameters() if p.requires_grad}
    backbone_trainable = {n for n in trainable if n.startswith("backbone.")}
    if finetune == "lora":  # adapters, plus GPT-2's fused q|k|v bias (lora_bias)
        assert backbone_trainable and all("lora_" in n or n.endswith("c_attn.base.bias") for n in backbone_trainable)
    elif finetune == "frozen":
        assert not backbone_trainable
    else:
        assert backbone_trainable == {n for n, _ in model.named_parameters() if n.startswith("backbone.")}
    # new layers always train, regulariser heads included (the reference left them frozen)
    for prefix in ("traj_embed.", "traj_embed.norm.", "prompt_embed.", "action_head.") + (
            ("prompt_encoder.mlp.0.", "prompt_encoder.mlp.2.") if reg != "none" else ()):
        assert any(n.startswith(prefix) for n in trainable), prefix
    before = {n: p.detach().clone() for n, p in model.named_parameters()}
    opt = loop.make_optimizer(model, cfg)
    in_opt = {id(p) for g in opt.param_groups for p in g["params"]}
    assert in_opt == {id(p) for p in model.parameters() if p.requires_grad}
    batches = []
    for _ in range(2):  # LoRA B starts at 0, so A moves only from the second step
        batch = sampler.sample_torch()
        batches.append(batch)
        loss, _ = total_loss(model(batch), batch, cfg.model)
        opt.zero_grad()
        loss.backward()
        opt.step()
    for n, p in model.named_parameters():
        changed = not torch.equal(before[n], p.detach())
        if n in trainable and "timestep" not in n:
            assert changed, f"{n} should train"
        if n not in trainable:
            assert not changed, f"{n} is frozen but changed"
    assert_timestep_rows_trained(model, before, batches)  # the tables skipped above, row by row


@pytest.mark.parametrize("arch", ["gpt2", "llama"])
def test_lora_checkpoint_holds_no_frozen_weights_and_reloads_exactly(tmp_path, fake_data, lm_dirs, arch):
    cfg = lpdt_cfg(tmp_path, lm_dirs, arch, "lora", "infonce", "model.backbone.lora_dropout=0.1")
    run = loop.train(cfg, progress=False)
    keys = load_file(str(find_checkpoint(run) / "model.safetensors")).keys()
    bb = [k for k in keys if k.startswith("backbone.")]
    assert bb and all("lora_" in k or k.endswith("c_attn.base.bias") for k in bb), "only adapters are stored"
    sampler, _ = loop.make_sampler(cfg)
    batch = sampler.sample_torch()
    a, _, _ = load_run(run)  # exact reload: tests/train/test_roundtrip.py
    b, _, _ = load_run(run)
    # the trained adapters matter: zeroing them changes the output
    with torch.no_grad():
        for n, p in b.named_parameters():
            if "lora_B" in n:
                p.zero_()
    assert not torch.allclose(a(batch)["action"], b(batch)["action"])


def test_parameter_counts_are_printed(tmp_path, fake_data, lm_dirs, capsys):
    loop.train(lpdt_cfg(tmp_path, lm_dirs, "llama", "lora", "none"), progress=False)
    out = capsys.readouterr().out
    assert "trainable" in out and "total parameters" in out and "paper's Table 7" in out
