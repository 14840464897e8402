"""Sequence-model variants: Reinformer / EDT token order and read-outs, EDT history search,
the Text-Embedding ablation's frozen LM, and training + reloading every variant."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

import lpdt.train.loop as loop
from lpdt.config import BackboneConfig, ModelConfig, make_config
from lpdt.errors import ConfigError
from lpdt.methods.dt.edt import PromptEDT, expand_lengths, history_lengths, truncate_history
from lpdt.methods.dt.prompt_dt import PromptDT, StepEmbedding
from lpdt.methods.dt.reinformer import PromptReinformer
from lpdt.runs import load_run
from lpdt.runs.checkpoint import checkpoint_state, find_checkpoint
from tests.models.test_prompt_dt import ACT, KP, OBS, K, batch

HIDDEN = 24


@pytest.fixture(scope="module")
def tiny_lm(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny GPT-2 causal LM saved as a local folder (odd sizes, no download)."""
    from transformers import GPT2Config, GPT2LMHeadModel

    root = tmp_path_factory.mktemp("lm") / "gpt2"
    torch.manual_seed(7)
    GPT2LMHeadModel(GPT2Config(n_embd=18, n_head=3, n_layer=2, vocab_size=37, n_positions=64,
                               bos_token_id=0, eos_token_id=0)).save_pretrained(root)
    return root


def tiny(variant: str = "reinformer", reg: str = "none", **kw: object) -> torch.nn.Module:
    bb = BackboneConfig(kind="scratch", n_layer=2, n_head=3, hidden=HIDDEN, dropout=0.0)
    cfg = ModelConfig(variant=variant, context_len=K, prompt_len=KP, embed_dropout=0.0, reg=reg, reg_hidden=16,
                      backbone=bb, **kw)
    cls = {"dt": PromptDT, "reinformer": PromptReinformer, "edt": PromptEDT}[variant]
    torch.manual_seed(0)
    return cls(cfg, OBS, ACT, max_timestep=30, n_train_tasks=4, action_high=torch.tensor([0.5, 1.0, 2.0])).eval()


def _changed(b: dict, key: str, step: int, delta: float = 3.0) -> dict:
    c = {k: v.clone() for k, v in b.items()}
    c[key][:, step] += delta
    return c


# ----------------------------------------------------------------------------- tokens and read-outs
def test_step_embedding_token_order() -> None:
    torch.manual_seed(0)
    emb = StepEmbedding(OBS, ACT, HIDDEN, 30, order="sRa")
    b = batch()
    tok, mask = emb(b["states"], b["actions"], b["rtg"], b["timesteps"], b["mask"])
    t = emb.timestep(b["timesteps"])
    torch.testing.assert_close(tok[:, 0::3], emb.state(b["states"]) + t)
    torch.testing.assert_close(tok[:, 1::3], emb.ret(b["rtg"]) + t)
    torch.testing.assert_close(tok[:, 2::3], emb.action(b["actions"]) + t)
    assert mask.shape == (2, 3 * K)
    with pytest.raises(ValueError):
        StepEmbedding(OBS, ACT, HIDDEN, 30, order="sRR")


@pytest.mark.parametrize("variant", ["reinformer", "edt"])
@pytest.mark.parametrize("step", range(K))
def test_rein_return_at_state_action_at_return_token(variant: str, step: int) -> None:
    """Tokens (s, R, a): R̂_t is read at s_t (never sees R_t), a_t at R_t (sees s_t and R_t)."""
    m = tiny(variant)
    b = batch(B=3)
    base = m(b)
    assert base["return"].shape == (3, K) and base["action"].shape == (3, K, ACT)
    # R_t: return at s_t and everything before unchanged; action at R_t changes
    out = m(_changed(b, "rtg", step))
    torch.testing.assert_close(out["return"][:, : step + 1], base["return"][:, : step + 1])
    torch.testing.assert_close(out["action"][:, :step], base["action"][:, :step])
    assert not torch.allclose(out["action"][:, step], base["action"][:, step])
    # a_t: neither prediction of step t (nor earlier) changes; the next step's do
    out = m(_changed(b, "actions", step, 0.7))
    torch.testing.assert_close(out["return"][:, : step + 1], base["return"][:, : step + 1])
    torch.testing.assert_close(out["action"][:, : step + 1], base["action"][:, : step + 1])
    if step + 1 < K:
        assert not torch.allclose(out["return"][:, step + 1], base["return"][:, step + 1])
    # s_t: both predictions of step t change, earlier ones do not
    out = m(_changed(b, "states", step))
    torch.testing.assert_close(out["return"][:, :step], base["return"][:, :step])
    assert not torch.allclose(out["return"][:, step], base["return"][:, step])
    assert not torch.allclose(out["action"][:, step], base["action"][:, step])


def test_rein_prompt_tokens_are_state_return_action() -> None:
    m = tiny("reinformer")
    b = batch()
    tok, _ = m.embed_prompt(b)
    t = m.prompt_embed.timestep(b["prompt_timesteps"])
    torch.testing.assert_close(tok[:, 0::3], m.prompt_embed.state(b["prompt_states"]) + t)
    assert not torch.allclose(m(b)["return"], m(_changed(b, "prompt_rtg", 1))["return"])


@pytest.mark.parametrize("reg", ["classifier", "infonce"])
def test_rein_regulariser_outputs(reg: str) -> None:
    out = tiny("reinformer", reg)(batch(B=5, second=True))
    assert out["task_logits" if reg == "classifier" else "z_pos"].shape == ((5, 4) if reg == "classifier" else (5, 16))


# ----------------------------------------------------------------------------- EDT history search
def test_history_lengths() -> None:
    assert history_lengths(20) == list(range(20, 0, -2))
    assert history_lengths(5, step=1) == [5, 4, 3, 2, 1]
    assert history_lengths(5, (2, 5, 2)) == [5, 2]
    with pytest.raises(ConfigError, match="edt_lengths"):
        history_lengths(5, (6,))


def test_expanded_lengths_match_separate_truncated_forwards() -> None:
    m = tiny("edt")
    b = batch(B=2)
    lengths = [4, 2, 1]
    big = m(expand_lengths(b, lengths))["return"].reshape(2, 3, K)  # [N, H, K]
    for j, h in enumerate(lengths):
        one = truncate_history(b, torch.full((2,), h))
        assert one["mask"].sum(1).tolist() == [h, h]
        assert float(one["states"][:, : K - h].abs().sum()) == 0.0
        torch.testing.assert_close(big[:, j, -1], m(one)["return"][:, -1], atol=1e-5, rtol=1e-5)
    # a shorter history is really a different input for the last step's return
    assert not torch.allclose(big[:, 0, -1], big[:, 2, -1])


# ----------------------------------------------------------------------------- Text-Embedding ablation
def test_text_embedding_lm_is_frozen_and_not_checkpointed(tiny_lm: Path) -> None:
    m = tiny("reinformer", "classifier", prompt_embed="text", text_lm=str(tiny_lm))
    lm = m.prompt_embed.lm
    assert lm.hidden_size == 18 and all(not p.requires_grad for p in lm.parameters())
    m.train()
    assert not lm.training and m.backbone.training
    before = {n: p.detach().clone() for n, p in lm.named_parameters()}
    cfg = make_config(overrides=["train.lr=1e-2"])
    opt = loop.make_optimizer(m, cfg)
    out = m(batch(B=4))
    (out["action"].pow(2).mean() + out["return"].pow(2).mean() + out["task_logits"].pow(2).mean()).backward()
    assert all(p.grad is None for p in lm.parameters())
    assert m.prompt_embed.steps.state.weight.grad is not None  # gradients reach the new layers through the LM
    opt.step()
    for n, p in lm.named_parameters():
        assert torch.equal(before[n], p.detach()), n
    assert not any(k.startswith("prompt_embed.lm.") for k in checkpoint_state(m))
    assert any(k.startswith("prompt_embed.proj.") for k in checkpoint_state(m))
    # the LM's hidden states are the prompt embeddings: the prompt still conditions the action
    m.eval()
    b = batch()
    assert not torch.allclose(m(b)["action"], m(_changed(b, "prompt_states", 0))["action"])


# ----------------------------------------------------------------------------- train + reload
VARIANTS = [
    ("reinformer", "none", []),
    ("reinformer", "classifier", []),
    ("reinformer", "infonce", []),
    ("edt", "classifier", ["eval.edt_lengths=[4,2]"]),
    ("dt", "none", ["model.prompt_embed=text"]),
    ("reinformer", "infonce", ["model.prompt_embed=text"]),
    ("reinformer", "classifier", ["model.backbone.kind=pretrained", "model.backbone.finetune=lora"]),
    ("edt", "infonce", ["model.backbone.kind=pretrained", "model.backbone.finetune=full"]),
]


@pytest.mark.parametrize(("variant", "reg", "extra"), VARIANTS)
def test_variant_trains(
    tmp_path: Path, fake_data: dict, tiny_lm: Path, variant: str, reg: str, extra: list[str]
) -> None:
    cfg = make_config(overrides=[
        f"runs_dir={tmp_path}/runs", "train.steps=3", "train.batch_per_task=1", "train.warmup_steps=1",
        "train.log_every=1", "train.ckpt_every=3", "model.backbone.n_layer=1", "model.backbone.hidden=24",
        "model.backbone.n_head=3", "model.context_len=4", "model.prompt_len=2", "train.lr=1e-2",
        f"model.variant={variant}", f"model.reg={reg}", f"model.backbone.lm={tiny_lm}", f"model.text_lm={tiny_lm}",
        *extra,
    ])
    run = loop.train(cfg, progress=False)
    assert variant in run.name or variant == "dt"
    lines = (run / "metrics.jsonl").read_text().splitlines()
    assert len(lines) == 3 and (variant == "dt") == ("return_loss" not in lines[0])
    stored = load_file(str(find_checkpoint(run) / "model.safetensors"))
    assert not any(k.startswith("prompt_embed.lm.") for k in stored)
    m1, cfg1, info = load_run(run)  # exact reload: tests/train/test_roundtrip.py
    assert type(m1).__name__ == {"dt": "PromptDT", "reinformer": "PromptReinformer", "edt": "PromptEDT"}[variant]
    fresh = loop.build_model(cfg1, info).eval()
    if variant != "dt":  # the return head trained too
        assert not torch.equal(m1.return_head.weight, fresh.return_head.weight)
