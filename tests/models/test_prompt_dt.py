import dataclasses

import pytest
import torch

from lpdt.config import BackboneConfig, ModelConfig
from lpdt.methods.dt.prompt_dt import PromptDT

OBS, ACT, K, KP = 5, 3, 4, 3


def tiny_model(reg="none", n_tasks=4, **bb):
    bbc = BackboneConfig(kind="scratch", n_layer=2, n_head=3, hidden=24, dropout=0.0, **bb)
    cfg = ModelConfig(context_len=K, prompt_len=KP, embed_dropout=0.0, reg=reg, reg_hidden=16, backbone=bbc)
    torch.manual_seed(0)
    return PromptDT(cfg, OBS, ACT, max_timestep=30, n_train_tasks=n_tasks,
                    action_high=torch.tensor([0.5, 1.0, 2.0])).eval()


def batch(B=2, seed=0, second=False, pad=0):
    g = torch.Generator().manual_seed(seed)
    b = {}
    for prefix, L in (("", K), ("prompt_", KP)) + ((("prompt2_", KP),) if second else ()):
        b[f"{prefix}states"] = torch.randn(B, L, OBS, generator=g)
        b[f"{prefix}actions"] = torch.rand(B, L, ACT, generator=g) * 2 - 1
        b[f"{prefix}rtg"] = torch.randn(B, L, 1, generator=g)
        b[f"{prefix}timesteps"] = torch.arange(L).repeat(B, 1) + 3
        b[f"{prefix}mask"] = torch.ones(B, L, dtype=torch.long)
    if pad:
        b["mask"][:, :pad] = 0
    b["task_index"] = torch.arange(B) % 4
    return b


def test_output_shapes_and_action_bounds():
    m = tiny_model()
    out = m(batch(B=6))
    assert out["action"].shape == (6, K, ACT)
    assert (out["action"].abs() <= torch.tensor([0.5, 1.0, 2.0])).all()


@pytest.mark.parametrize("reg", ["classifier", "infonce"])
def test_regulariser_outputs(reg):
    m = tiny_model(reg)
    out = m(batch(B=5, second=True))
    if reg == "classifier":
        assert out["task_logits"].shape == (5, 4)
    else:
        assert out["z"].shape == out["z_pos"].shape == (5, 16)
    assert set(m(batch(B=5, second=True), with_reg=False)) == {"action"}


@pytest.mark.parametrize("step", range(K))
def test_causal_a_later_token_never_changes_an_earlier_prediction(step):
    """Action at step t is read at the state token: it sees R_t, s_t and earlier, never a_t."""
    m = tiny_model()
    b = batch(B=3)
    base = m(b)["action"]
    # change the action of `step` and everything of later steps
    c = {k: v.clone() for k, v in b.items()}
    c["actions"][:, step:] += 5.0
    c["states"][:, step + 1:] -= 3.0
    c["rtg"][:, step + 1:] *= -4.0
    out = m(c)["action"]
    torch.testing.assert_close(out[:, : step + 1], base[:, : step + 1])
    if step + 1 < K:
        assert not torch.allclose(out[:, step + 1:], base[:, step + 1:])


def test_current_state_and_return_do_affect_the_prediction():
    m = tiny_model()
    b = batch()
    base = m(b)["action"][:, 1]
    for key in ("states", "rtg"):
        c = {k: v.clone() for k, v in b.items()}
        c[key][:, 1] += 2.0
        assert not torch.allclose(m(c)["action"][:, 1], base)


def test_prompt_conditions_the_prediction():
    m = tiny_model()
    b = batch()
    c = {k: v.clone() for k, v in b.items()}
    c["prompt_states"] += 1.0
    assert not torch.allclose(m(b)["action"], m(c)["action"])


def test_padded_steps_do_not_change_real_predictions():
    m = tiny_model()
    b = batch(B=2, pad=2)
    base = m(b)["action"][:, 2:]
    c = {k: v.clone() for k, v in b.items()}
    for key in ("states", "actions", "rtg"):
        c[key][:, :2] = torch.randn_like(c[key][:, :2]) * 7
    torch.testing.assert_close(m(c)["action"][:, 2:], base, atol=1e-5, rtol=1e-5)


def test_parameter_groups_partition_trainable_parameters():
    m = tiny_model("classifier")
    new, lm = m.new_parameters(), m.lm_parameters()
    ids = {id(p) for p in new} | {id(p) for p in lm}
    assert len(ids) == len(new) + len(lm)
    assert ids == {id(p) for p in m.parameters() if p.requires_grad}
    assert any(p is m.prompt_encoder.mlp[2].weight for p in new) and any(p is m.action_head.weight for p in new)


def test_config_is_frozen():
    with pytest.raises(dataclasses.FrozenInstanceError):
        tiny_model().cfg.reg = "x"


def test_asymmetric_action_bounds_are_respected():
    """tanh is mapped onto [low, high], not onto [-high, high]."""
    bbc = BackboneConfig(kind="scratch", n_layer=1, n_head=3, hidden=24, dropout=0.0)
    cfg = ModelConfig(context_len=K, prompt_len=KP, embed_dropout=0.0, backbone=bbc)
    low, high = torch.tensor([0.0, -2.0, 1.0]), torch.tensor([1.0, -1.0, 3.0])
    m = PromptDT(cfg, OBS, ACT, max_timestep=30, n_train_tasks=4, action_high=high, action_low=low).eval()
    with torch.no_grad():
        a = m(batch(B=5))["action"]
        assert ((a >= low) & (a <= high)).all()
        m.action_head.weight.zero_()
        for bias, want in ((50.0, high), (-50.0, low), (0.0, (low + high) / 2)):
            m.action_head.bias.fill_(bias)
            torch.testing.assert_close(m(batch())["action"], want.expand(2, K, ACT), rtol=0, atol=1e-5)
    with pytest.raises(ValueError, match="low < high"):
        PromptDT(cfg, OBS, ACT, max_timestep=30, n_train_tasks=4, action_high=low, action_low=high)


def test_embedding_order_matches_the_papers_code():
    """Trajectory: LayerNorm(stack(E_R R, E_s s, E_a a)) + E_t(t); prompt: + E*_t(t), no LayerNorm."""
    m = tiny_model()
    with torch.no_grad():
        m.traj_embed.norm.weight.uniform_(0.5, 1.5)  # a non-identity LayerNorm
        b = batch()
        emb = m.traj_embed
        tok = torch.stack([emb.ret(b["rtg"]), emb.state(b["states"]), emb.action(b["actions"])], dim=2)
        tok = tok.reshape(2, 3 * K, -1)  # [B, 3K, E]
        t = emb.timestep(b["timesteps"]).repeat_interleave(3, dim=1)
        got, _ = emb(b["states"], b["actions"], b["rtg"], b["timesteps"], b["mask"])
        torch.testing.assert_close(got, torch.nn.functional.layer_norm(tok, (24,), emb.norm.weight, emb.norm.bias)
                                   + t, rtol=0, atol=1e-6)
        pe = m.prompt_embed
        ptok = torch.stack([pe.ret(b["prompt_rtg"]), pe.state(b["prompt_states"]), pe.action(b["prompt_actions"])],
                           dim=2).reshape(2, 3 * KP, -1) + pe.timestep(b["prompt_timesteps"]).repeat_interleave(3, 1)
        pgot, _ = m.embed_prompt(b)
        torch.testing.assert_close(pgot, ptok, rtol=0, atol=1e-6)
        assert isinstance(pe.norm, torch.nn.Identity)


def test_embeddings_are_dropped_once(lm_dirs):
    """GPT-2 drops its input embeddings itself (embd_pdrop); only a backbone without one gets ours."""
    def model(**bb):
        cfg = ModelConfig(context_len=K, prompt_len=KP, embed_dropout=0.3, backbone=BackboneConfig(**bb))
        return PromptDT(cfg, OBS, ACT, max_timestep=30, n_train_tasks=4)

    scratch = model(kind="scratch", n_layer=1, n_head=3, hidden=24, dropout=0.2)
    assert isinstance(scratch.embed_drop, torch.nn.Identity) and scratch.backbone.model.drop.p == 0.2
    gpt2 = model(kind="pretrained", lm=str(lm_dirs["gpt2"]))
    assert isinstance(gpt2.embed_drop, torch.nn.Identity) and gpt2.backbone.has_embed_dropout
    llama = model(kind="pretrained", lm=str(lm_dirs["llama"]))
    assert isinstance(llama.embed_drop, torch.nn.Dropout) and llama.embed_drop.p == 0.3
    drops = [m for m in scratch.modules() if isinstance(m, torch.nn.Dropout) and m.p > 0]
    # embd_pdrop once + per layer attn/resid dropouts; none of ours on the embeddings
    assert sum(1 for m in drops if m is scratch.backbone.model.drop) == 1


def _head_model(reg, **kw):
    bbc = BackboneConfig(kind="scratch", n_layer=1, n_head=3, hidden=24, dropout=0.0)
    cfg = ModelConfig(context_len=K, prompt_len=KP, embed_dropout=0.0, reg=reg, backbone=bbc, **kw)
    torch.manual_seed(0)
    return PromptDT(cfg, OBS, ACT, max_timestep=30, n_train_tasks=4)


def _linear_shapes(module):
    return [tuple(m.weight.shape) for m in module.modules() if isinstance(m, torch.nn.Linear)]


def test_regulariser_heads_have_panxulab_lpdts_layer_shapes():
    """Reference: Linear(E, h) -> ReLU -> Linear(h, n_tasks) (classifier) / Linear(h, h) (InfoNCE), h = the
    backbone width E (24 here) when reg_hidden is empty; ``deep`` keeps lpdt's earlier E -> h -> h -> n."""
    clf = _head_model("classifier")
    assert _linear_shapes(clf.prompt_encoder) == [(24, 24), (4, 24)] and clf.classifier is None
    nce = _head_model("infonce")
    assert _linear_shapes(nce.prompt_encoder) == [(24, 24), (24, 24)]
    deep = _head_model("classifier", reg_arch="deep", reg_hidden=16)
    assert _linear_shapes(deep.prompt_encoder) == [(16, 24), (16, 16)] and _linear_shapes(deep.classifier) == [(4, 16)]
    assert isinstance(clf.prompt_encoder.mlp[1], torch.nn.ReLU)
    out = clf(batch(B=3))
    torch.testing.assert_close(out["task_logits"], clf.prompt_encoder(*clf.embed_prompt(batch(B=3))))


def test_a_frozen_head_still_trains_the_prompt_embeddings():
    """``reg_head_trainable=false`` (LPDT's code): the head keeps its init, but the regulariser's gradient
    reaches the prompt embeddings through it."""
    m = _head_model("classifier", reg_head_trainable=False)
    assert not any(p.requires_grad for p in m.prompt_encoder.parameters())
    assert not any(p is q for p in m.new_parameters() for q in m.prompt_encoder.parameters())
    b = batch(B=4)
    loss = torch.nn.functional.cross_entropy(m(b)["task_logits"], b["task_index"])
    loss.backward()
    assert all(p.grad is None for p in m.prompt_encoder.parameters())
    assert m.prompt_embed.state.weight.grad is not None and m.prompt_embed.state.weight.grad.abs().sum() > 0
