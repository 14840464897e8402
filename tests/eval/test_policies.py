"""Reinformer / EDT evaluation policies: what they feed the model, how many forwards, which length."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from lpdt.config import EvalConfig, ModelConfig
from lpdt.data.arrays import StateNorm
from lpdt.envs import get_family
from lpdt.envs.rollout import run_batched
from lpdt.eval.evaluate import make_policy
from lpdt.methods.dt.policy import DTPolicy, EDTPolicy, ReinformerPolicy, prompt_window
from tests.conftest import make_episodes

K = 6


class Recorder(torch.nn.Module):
    """A stub model that records every batch it is called with; subclasses define ``predict``."""

    def __init__(self) -> None:
        super().__init__()
        self.calls: list[dict[str, torch.Tensor]] = []

    def forward(self, batch: dict[str, torch.Tensor], with_reg: bool = True) -> dict[str, torch.Tensor]:
        self.calls.append({k: v.clone() for k, v in batch.items()})
        return self.predict(batch, *batch["states"].shape[:2])


class StubRein(Recorder):
    """Predicts return = 0.1·t + 0.01·env at the state token, a fixed action."""

    def predict(self, batch: dict[str, torch.Tensor], B: int, L: int) -> dict[str, torch.Tensor]:
        ret = 0.1 * batch["timesteps"].float() + 0.01 * torch.arange(B).float()[:, None]  # [B, L]
        return {"return": ret, "action": torch.full((B, L, 2), 0.05)}


class StubEDT(Recorder):
    """Predicted max return −(h − 3)² + 0.1·(env id), h = real steps in the window: length 3 is best."""

    def predict(self, batch: dict[str, torch.Tensor], B: int, L: int) -> dict[str, torch.Tensor]:
        h = batch["mask"].sum(1).float()  # [B]
        env = batch["prompt_states"][:, 0, 0]  # [B] set to the env index by the test
        ret = (-((h - 3) ** 2) + 0.1 * env)[:, None].expand(B, L)  # [B, L]
        action = (0.01 * h)[:, None, None].expand(B, L, 2)  # [B, L, 2] encodes the length used
        return {"return": ret, "action": action}


def _setup(n_per_task: int = 2) -> tuple:
    fam = get_family("point_robot")
    tasks = fam.test_tasks[:2]
    eps = make_episodes(tasks, n_eps=1, T=20, obs_dim=2, act_dim=2)
    rng = np.random.default_rng(0)
    prompts = [prompt_window(eps[t][0], 3, rng) for t in tasks for _ in range(n_per_task)]
    for i, p in enumerate(prompts):
        p["states"][0, 0] = i  # env id, read by StubEDT (norm below is the identity)
    norm = StateNorm(np.zeros(2, np.float32), np.ones(2, np.float32))
    return fam, tasks, prompts, norm


def test_reinformer_writes_its_predicted_return_into_the_sequence() -> None:
    fam, tasks, prompts, norm = _setup()
    model = StubRein()
    pol = ReinformerPolicy(model, prompts, norm, 10.0, 0.0, K, 20, 2, rein_inference="predicted")
    run_batched(fam, tasks, 2, pol, seed=0)
    assert len(model.calls) == 2 * fam.max_episode_steps, "two batched forwards per env step"
    for t in (0, 3, 7):
        first, second = model.calls[2 * t], model.calls[2 * t + 1]
        predicted = 0.1 * t + 0.01 * torch.arange(4).float()  # StubRein's return at s_t
        torch.testing.assert_close(second["rtg"][:, -1, 0], predicted)
        # the second forward differs from the first only in R_t
        torch.testing.assert_close(second["states"], first["states"])
        if t >= 1:  # earlier slots hold the earlier predictions, not target-minus-rewards
            torch.testing.assert_close(second["rtg"][:, -2, 0], 0.1 * (t - 1) + 0.01 * torch.arange(4).float())


def test_reinformer_target_mode_is_dt_conditioning_with_one_forward() -> None:
    fam, tasks, prompts, norm = _setup()
    model, spy = StubRein(), StubRein()
    run_batched(fam, tasks, 2, ReinformerPolicy(model, prompts, norm, 10.0, 3.0, K, 20, 2, rein_inference="target"), 0)
    run_batched(fam, tasks, 2, DTPolicy(spy, prompts, norm, 10.0, 3.0, K, 20, 2), 0)
    assert len(model.calls) == fam.max_episode_steps
    for a, b in zip(model.calls, spy.calls, strict=True):
        torch.testing.assert_close(a["rtg"], b["rtg"])
    assert float(model.calls[0]["rtg"][0, -1, 0]) == pytest.approx(0.3)


@pytest.mark.parametrize("mode", ["predicted", "target"])
def test_edt_picks_the_history_length_with_the_highest_predicted_return(mode: str) -> None:
    fam, tasks, prompts, norm = _setup()
    model = StubEDT()
    lengths = [6, 4, 3, 1]
    pol = EDTPolicy(model, prompts, norm, 10.0, 0.0, K, 20, 2, lengths=lengths, rein_inference=mode)
    run_batched(fam, tasks, 2, pol, seed=0)
    per_step = 2 if mode == "predicted" else 1
    assert len(model.calls) == per_step * fam.max_episode_steps
    n, t = 4, 8
    first = model.calls[per_step * t]
    assert first["states"].shape[0] == n * len(lengths), "all lengths of all envs in one forward"
    assert first["mask"].sum(1).reshape(n, -1)[0].tolist() == [6, 4, 3, 1]
    assert pol.chosen.tolist() == [3] * n
    np.testing.assert_allclose(pol.actions[:, t], 0.03)  # acted from the 3-step history
    np.testing.assert_allclose(pol.actions[:, 0], 0.01)  # at t = 0 every length holds one step
    if mode == "predicted":
        second = model.calls[per_step * t + 1]
        assert second["mask"].sum(1).tolist() == [3] * n
        assert float(second["states"][:, : K - 3].abs().sum()) == 0.0
        torch.testing.assert_close(second["rtg"][:, -1, 0], 0.1 * torch.arange(n).float())  # its R̃ at step t


def test_make_policy_follows_the_variant() -> None:
    _, _, prompts, norm = _setup()
    args = (torch.nn.Identity(), prompts, norm, 10.0, 0.0)
    ecfg = EvalConfig(rein_inference="target", edt_length_step=2)
    kinds = {v: make_policy(args[0], ModelConfig(variant=v, context_len=K), ecfg, *args[1:], 20, 2)
             for v in ("dt", "reinformer", "edt")}
    assert {v: type(p) for v, p in kinds.items()} == {"dt": DTPolicy, "reinformer": ReinformerPolicy, "edt": EDTPolicy}
    assert kinds["edt"].lengths == [6, 4, 2] and kinds["edt"].mode == kinds["reinformer"].mode == "target"
