"""The GPU path (``pytest -m gpu``; skipped without CUDA): CUDA training steps under bf16 autocast,
torch.compile, fused AdamW, a CUDA resume that reproduces the loss curve, the SAC ensemble and the
batched (fast and plain) evaluation on CUDA.

``LPDT_GPU_TEST_DEVICE=cpu pytest -m gpu tests/gpu`` runs the same tests on the CPU, to check the
tests themselves on a machine without a GPU (``benchmarks/gpu_check.sh`` runs them on the GPU).
"""

from __future__ import annotations

import os

import numpy as np
import pytest
import torch

import lpdt.methods.dt.learner as dtl
import lpdt.train.loop as loop
from lpdt.collect.policy import Policy, rollout
from lpdt.collect.sac_ensemble import train_ensemble
from lpdt.config import CollectConfig
from lpdt.envs import get_family
from tests.eval.test_fast import _backbone, _model, _rollout
from tests.train.test_loop import _losses, tiny_cfg

DEVICE = os.environ.get("LPDT_GPU_TEST_DEVICE", "cuda")
pytestmark = [
    pytest.mark.gpu,
    pytest.mark.skipif(DEVICE == "cuda" and not torch.cuda.is_available(), reason="needs a CUDA GPU"),
]
NO_DROPOUT = ("model.backbone.dropout=0.0", "model.embed_dropout=0.0")


def _cfg(tmp_path, *ov: str):
    return tiny_cfg(tmp_path, f"device={DEVICE}", *ov)


def test_cuda_training_under_bf16_autocast_is_close_to_fp32_and_trains(tmp_path, fake_data) -> None:
    """train.amp=auto is bf16 autocast on CUDA: finite, close to fp32 at the first step, and it learns."""
    from tests.train.test_optim import _fixed_batch_losses

    amp = "auto" if DEVICE == "cuda" else "bf16"
    fp32 = _fixed_batch_losses(tmp_path, "none", device=DEVICE)
    bf16 = _fixed_batch_losses(tmp_path, amp, device=DEVICE)
    assert np.isfinite(bf16).all()
    assert bf16[0] == pytest.approx(fp32[0], rel=0.05)
    assert bf16[-1] < 0.5 * bf16[0]
    run = loop.train(_cfg(tmp_path, "name=amp"), progress=False)  # the whole loop, default amp on CUDA
    assert np.isfinite(_losses(run)).all() and len(_losses(run)) == 6


def test_fused_adamw_on_cuda_matches_the_unfused_step(tmp_path, fake_data) -> None:
    cfg = _cfg(tmp_path, "train.lr=1e-2", "train.weight_decay=0.1", *NO_DROPOUT)
    sampler, info = loop.make_sampler(cfg)
    batch = sampler.sample_torch(DEVICE)
    models, opts = [], []
    for fused in (True, False):
        model = loop.build_model(cfg, info).to(DEVICE)
        opt = loop.make_optimizer(model, cfg)
        if not fused:  # the reference: the same groups, the plain for-loop implementation
            groups = [{"params": g["params"], "lr": g["lr"], "weight_decay": g["weight_decay"]}
                      for g in opt.param_groups]
            opt = torch.optim.AdamW(groups, lr=cfg.train.lr, foreach=False, fused=False)
        for _ in range(3):
            dtl.train_step(cfg, model, batch, opt, [p for p in model.parameters() if p.requires_grad],
                            torch.device(DEVICE))
        models.append(model)
        opts.append(opt)
    if DEVICE == "cuda":
        assert opts[0].defaults.get("fused") is True and all(g["fused"] for g in opts[0].param_groups)
    assert not opts[1].defaults.get("fused") and not any(g.get("fused") for g in opts[1].param_groups)
    for (n, a), b in zip(models[0].named_parameters(), models[1].parameters(), strict=True):
        torch.testing.assert_close(a, b, rtol=1e-4, atol=1e-6, msg=n)


def test_compiled_training_matches_eager(tmp_path, fake_data) -> None:
    """train.compile=true: torch.compile'd steps give eager's losses (no dropout: RNG streams differ)."""
    eager = _losses(loop.train(_cfg(tmp_path, "name=eager", "train.amp=none", *NO_DROPOUT), progress=False))
    comp = _losses(loop.train(_cfg(tmp_path, "name=comp", "train.amp=none", "train.compile=true", *NO_DROPOUT),
                              progress=False))
    assert comp == pytest.approx(eager, rel=1e-3, abs=1e-6)


@pytest.mark.parametrize("amp", ["none", "auto"])
def test_cuda_resume_reproduces_the_loss_curve(tmp_path, fake_data, amp: str) -> None:
    full = loop.train(_cfg(tmp_path, "name=full", f"train.amp={amp}"), progress=False)
    part = loop.train(_cfg(tmp_path, "name=part", f"train.amp={amp}", "train.steps=3"), progress=False)
    loop.train(loop.resume_config(part, ["train.steps=6"]), resume=True, progress=False)
    # fp32: to float round-off; bf16 autocast: to bf16 precision (CUDA attention backward kernels may
    # accumulate in a nondeterministic order, which bf16 rounding can make visible)
    rel = 1e-5 if amp == "none" else 1e-2
    assert _losses(part) == pytest.approx(_losses(full), rel=rel, abs=1e-6)


def test_sac_ensemble_learns_point_robot_on_cuda() -> None:
    fam = get_family("point_robot")
    tasks = [0, 1, 2, 3]
    cfg = CollectConfig(learning_starts=100, batch_size=128, checkpoint_every=400)
    res = train_ensemble(fam, tasks, 1200, cfg, seed=0, device=DEVICE, keep_episodes=0)
    trained = rollout(Policy(res.actor[1200], res.low, res.high), fam, tasks, 2, False, [1, 2, 3, 4])
    goals = np.array([fam.task_params(t)["goal"] for t in tasks])
    final = np.array([row[0].last_observation for row in trained])
    assert np.mean(np.linalg.norm(final - goals, axis=1)) < 0.3  # it walks to the goal


@pytest.mark.parametrize("variant,kind,ekw", [("dt", "scratch", {}), ("dt", "llama", {}),
                                              ("reinformer", "gpt2_wpe", {"rein_inference": "predicted"}),
                                              ("edt", "scratch", {"rein_inference": "predicted"})])
def test_batched_eval_on_cuda_fast_equals_plain_and_cpu(variant: str, kind: str, ekw: dict, lm_dirs) -> None:
    model = _model(variant, _backbone(kind, lm_dirs))
    cpu = _rollout(model, variant, False, **ekw)
    model = model.to(DEVICE)
    plain = _rollout(model, variant, False, device=DEVICE, **ekw)
    fast = _rollout(model, variant, True, device=DEVICE, **ekw)
    np.testing.assert_allclose(fast, plain, atol=1e-5, rtol=1e-4)
    np.testing.assert_allclose(plain, cpu, atol=1e-4, rtol=1e-3)
