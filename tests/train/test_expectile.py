"""Expectile loss (Reinformer / EDT return head) by hand, and its place in the total loss."""

from __future__ import annotations

import math

import pytest
import torch

from lpdt.config import ModelConfig
from lpdt.methods.dt.losses import expectile_loss, masked_action_mse, total_loss

PRED = torch.tensor([[1.0, 3.0], [2.0, 0.0]])
TARGET = torch.tensor([[2.0, 1.0], [2.0, 5.0]])
MASK = torch.tensor([[1, 1], [1, 0]])  # the Δ = 5 step is padding


@pytest.mark.parametrize(("m", "expected"), [
    (0.9, (0.9 * 1 + 0.1 * 4 + 0.9 * 0) / 3),  # Δ = 1 (under-estimate): m; Δ = -2 (over): 1 - m
    (0.2, (0.2 * 1 + 0.8 * 4 + 0.2 * 0) / 3),
    (0.5, (0.5 * 1 + 0.5 * 4) / 3),  # half the squared error
])
def test_expectile_loss_by_hand(m: float, expected: float) -> None:
    assert math.isclose(float(expectile_loss(PRED, TARGET, MASK, m)), expected, rel_tol=1e-6)


def test_high_expectile_prefers_the_maximum() -> None:
    y = torch.arange(10.0)[None, :]  # [1, 10] returns 0..9
    mask = torch.ones_like(y)
    at_max = expectile_loss(torch.full_like(y, 9.0), y, mask, 0.99)
    at_mean = expectile_loss(torch.full_like(y, 4.5), y, mask, 0.99)
    assert at_max < at_mean
    low_at_max = expectile_loss(torch.full_like(y, 9.0), y, mask, 0.01)
    assert low_at_max > expectile_loss(torch.full_like(y, 4.5), y, mask, 0.01)  # m < 0.5: the reverse


def test_total_loss_adds_eta_times_the_return_loss_on_the_same_step_target() -> None:
    g = torch.Generator().manual_seed(0)
    batch = {"actions": torch.rand(2, 3, 4, generator=g), "rtg": torch.randn(2, 3, 1, generator=g),
             "mask": torch.tensor([[0, 1, 1], [1, 1, 1]])}
    out = {"action": torch.rand(2, 3, 4, generator=g), "return": torch.randn(2, 3, generator=g)}
    cfg = ModelConfig(variant="reinformer", return_weight=0.3, expectile=0.8)
    loss, parts = total_loss(out, batch, cfg)
    act = masked_action_mse(out["action"], batch["actions"], batch["mask"])
    ret = expectile_loss(out["return"], batch["rtg"][..., 0], batch["mask"], 0.8)
    assert math.isclose(float(loss), float(act + 0.3 * ret), rel_tol=1e-6)
    assert parts["return_loss"] == pytest.approx(float(ret))
    # the target of the return predicted at s_t is R_t itself (no one-step shift)
    exact = {**out, "return": batch["rtg"][..., 0].clone()}
    assert total_loss(exact, batch, cfg)[1]["return_loss"] == 0.0
    # DT has no return head and no return term
    assert "return_loss" not in total_loss({"action": out["action"]}, batch, ModelConfig())[1]
