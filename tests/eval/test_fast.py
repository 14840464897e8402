"""eval.fast: the KV-cached rollout gives the plain path's actions, for every variant and backbone shape."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lpdt.config import BackboneConfig, EvalConfig, ModelConfig
from lpdt.data.arrays import StateNorm
from lpdt.envs import get_family
from lpdt.envs.rollout import run_batched
from lpdt.eval.evaluate import make_policy
from lpdt.methods.dt.edt import PromptEDT
from lpdt.methods.dt.fast import FastDTPolicy, FastEDTPolicy, FastReinformerPolicy, supports_fast
from lpdt.methods.dt.policy import prompt_window
from lpdt.methods.dt.prompt_dt import PromptDT
from lpdt.methods.dt.reinformer import PromptReinformer
from tests.conftest import make_episodes

K, KP = 6, 3
CLS = {"dt": PromptDT, "reinformer": PromptReinformer, "edt": PromptEDT}


def _model(variant: str, backbone: BackboneConfig, **mkw: object) -> torch.nn.Module:
    torch.manual_seed(0)
    cfg = ModelConfig(variant=variant, context_len=K, prompt_len=KP, backbone=backbone, **mkw)
    model = CLS[variant](cfg, 2, 2, 20, 3, action_high=torch.tensor([0.1, 0.1]))
    with torch.no_grad():  # LoRA's B starts at zero: make the adapters matter
        for name, p in model.named_parameters():
            if "lora_B" in name:
                p.normal_(0.0, 0.3)
    return model.eval()


def _backbone(kind: str, lm_dirs: dict) -> BackboneConfig:
    if kind == "scratch":
        return BackboneConfig(kind="scratch", n_layer=2, n_head=3, hidden=24, dropout=0.0)
    if kind == "scratch_wpe":  # learned absolute positions kept: positions must match
        return BackboneConfig(kind="scratch", n_layer=2, n_head=3, hidden=24, dropout=0.0, position_embeddings=True)
    lm = str(lm_dirs["gpt2" if kind.startswith("gpt2") else "llama"])
    return BackboneConfig(kind="pretrained", lm=lm, finetune="lora", lora_r=4, lora_dropout=0.0,
                          position_embeddings=kind == "gpt2_wpe")


#: prompt episode lengths of the two tasks: by default a mixed batch, a 2-step prompt episode (shorter than
#: K* = 3: its window is left-padded, prompt positions skip the pad) beside a full-length one, so each row
#: must keep its own prompt mask, length and positions (row 0's for every row gives other actions)
MIXED, SHORT = (2, 20), (2, 2)


def _prompts(lengths: tuple[int, int]) -> list[dict[str, np.ndarray]]:
    fam = get_family("point_robot")
    tasks = fam.test_tasks[:2]
    rng = np.random.default_rng(0)
    out = []
    for t, T in zip(tasks, lengths, strict=True):
        ep = make_episodes([t], n_eps=1, T=T, obs_dim=2, act_dim=2)[t][0]
        ep.observations[:] = ep.observations / 1000.0  # keep inputs O(1)
        w = prompt_window(ep, KP, rng)
        assert w["mask"].sum() == min(T, KP)
        out += [w, w]  # the task's two episodes
    return out


def _rollout(model: torch.nn.Module, variant: str, fast: bool, lengths: tuple[int, int] = MIXED,
             device: str = "cpu", **ekw: object) -> np.ndarray:
    fam = get_family("point_robot")
    norm = StateNorm(np.zeros(2, np.float32), np.full(2, 0.5, np.float32))
    ecfg = EvalConfig(fast=fast, **ekw)
    pol = make_policy(model, model.cfg, ecfg, _prompts(lengths), norm, 10.0, 0.0, fam.max_episode_steps, 2, device)
    assert supports_fast(model) and isinstance(pol, (FastDTPolicy, FastReinformerPolicy, FastEDTPolicy)) == fast
    run_batched(fam, fam.test_tasks[:2], 2, pol, seed=0)
    return pol.actions.copy()  # [N, T, act]


CASES = [
    ("dt", "scratch", {}), ("dt", "scratch_wpe", {}), ("dt", "gpt2", {}), ("dt", "gpt2_wpe", {}), ("dt", "llama", {}),
    ("reinformer", "scratch", {"rein_inference": "predicted"}),
    ("reinformer", "llama", {"rein_inference": "predicted"}),
    ("reinformer", "scratch", {"rein_inference": "target"}),
    ("edt", "scratch", {"rein_inference": "predicted", "edt_lengths": (6, 4, 3, 1)}),
    ("edt", "llama", {"rein_inference": "predicted"}), ("edt", "gpt2_wpe", {"rein_inference": "target"}),
]


@pytest.mark.parametrize("variant,kind,ekw", CASES, ids=[f"{v}-{k}-{e.get('rein_inference', '')}" for v, k, e in CASES])
def test_fast_rollout_gives_the_plain_actions(variant: str, kind: str, ekw: dict, lm_dirs: dict) -> None:
    """Same actions on a batch whose rows have prompts of different lengths (MIXED)."""
    model = _model(variant, _backbone(kind, lm_dirs))
    plain = _rollout(model, variant, False, **ekw)
    fast = _rollout(model, variant, True, **ekw)
    assert np.abs(plain).max() > 1e-3 and np.unique(plain.round(6)).size > 10, "a non-trivial policy"
    np.testing.assert_allclose(fast, plain, atol=2e-6, rtol=1e-5)


@pytest.mark.parametrize("kind", ["scratch_wpe", "llama"])
def test_fast_rollout_with_a_left_padded_prompt(kind: str, lm_dirs: dict) -> None:
    """Prompt padding on every row: the cached prompt keeps its mask and the window's positions skip the pad."""
    model = _model("dt", _backbone(kind, lm_dirs))
    np.testing.assert_allclose(_rollout(model, "dt", True, SHORT), _rollout(model, "dt", False, SHORT),
                               atol=2e-6, rtol=1e-5)


@pytest.mark.parametrize("variant,text_lm,ekw", [("dt", "gpt2", {}), ("dt", "llama", {}),
                                                 ("reinformer", "gpt2", {"rein_inference": "predicted"})],
                         ids=["dt-gpt2", "dt-llama", "reinformer-gpt2"])
def test_fast_rollout_with_a_text_embedded_prompt(variant: str, text_lm: str, ekw: dict, lm_dirs: dict) -> None:
    """model.prompt_embed=text (a frozen LM embeds the prompt) takes the fast path by default: same actions."""
    model = _model(variant, _backbone("scratch", lm_dirs), prompt_embed="text", text_lm=str(lm_dirs[text_lm]))
    assert type(model.prompt_embed).__name__ == "TextPromptEmbedding"
    plain = _rollout(model, variant, False, **ekw)
    fast = _rollout(model, variant, True, **ekw)
    assert np.abs(plain).max() > 1e-3 and np.unique(plain.round(6)).size > 10, "a non-trivial policy"
    np.testing.assert_allclose(fast, plain, atol=2e-6, rtol=1e-5)


def test_fast_dt_runs_three_tokens_per_step_then_the_window_up_to_s_t(lm_dirs: dict) -> None:
    """Prompt once; while t < K three new tokens per step (the first step: R_0, s_0); then 3K − 1 tokens."""
    model = _model("dt", _backbone("scratch", lm_dirs))
    widths: list[int] = []
    inner = model.backbone.forward_cached

    def spy(x: torch.Tensor, *a: object) -> torch.Tensor:
        widths.append(int(x.shape[1]))
        return inner(x, *a)

    model.backbone.forward_cached = spy  # type: ignore[method-assign]
    _rollout(model, "dt", True)
    T = get_family("point_robot").max_episode_steps
    assert widths == [3 * KP, 2] + [3] * (K - 1) + [3 * K - 1] * (T - K)


def test_fast_reinformer_adds_the_predicted_return_as_one_token(lm_dirs: dict) -> None:
    model = _model("reinformer", _backbone("scratch", lm_dirs))
    widths: list[int] = []
    inner = model.backbone.forward_cached
    model.backbone.forward_cached = lambda x, *a: (widths.append(int(x.shape[1])), inner(x, *a))[1]  # type: ignore
    _rollout(model, "reinformer", True, rein_inference="predicted")
    # prompt; step 0: s_0 | R_0; steps 1..K-1: a, s | R; sliding: window up to s_t | R_t
    assert widths[:5] == [3 * KP, 1, 1, 2, 1]
    assert widths[2 * K + 1: 2 * K + 3] == [3 * K - 2, 1]


def test_eval_fast_is_a_documented_config_key() -> None:
    from lpdt.config import field_docs, make_config

    assert make_config(overrides=["eval.fast=false"]).eval.fast is False
    assert make_config().eval.fast is True
    assert "plain reference path" in field_docs(EvalConfig)["fast"]
