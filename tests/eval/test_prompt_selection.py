"""Prompt selection by online return (paper Table 7): best candidate, one batched rollout, budget."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import lpdt.eval.evaluate as evaluate
import lpdt.methods.dt.prompt_selection as prompt_selection
import lpdt.train.loop as loop
from lpdt.config import make_config
from lpdt.errors import ConfigError
from lpdt.methods.dt.prompt_selection import SELECT_SEED_OFFSET, draw_candidates, select_prompts
from tests.conftest import make_episodes


class RewardIsActionEnv:
    """One-dimensional stub env: reward = action[0] each step, 4 steps."""

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict]:
        self.seed = seed
        return np.zeros(1, np.float32), {}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict]:
        return np.zeros(1, np.float32), float(action[0]), False, False, {}

    def close(self) -> None:
        pass


class StubFamily:
    max_episode_steps = 4

    def __init__(self) -> None:
        self.made: list[int] = []

    def make_env(self, task: int) -> RewardIsActionEnv:
        self.made.append(task)
        return RewardIsActionEnv()


class PromptValuePolicy:
    """Env i acts with the value written in its prompt (plus noise that differs per episode)."""

    def __init__(self, env_prompts: list[dict[str, np.ndarray]]) -> None:
        self.value = np.array([p["states"][-1, 0] for p in env_prompts], np.float32)  # [N]
        self.noise = np.tile([0.05, -0.05], len(env_prompts) // 2).astype(np.float32)  # mean 0 per candidate

    def reset(self, n: int) -> None:
        assert n == len(self.value)

    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        return (self.value + self.noise)[:, None]

    def observe(self, rewards: np.ndarray) -> None:
        pass


def _cand(value: float) -> dict[str, np.ndarray]:
    return {"states": np.full((2, 1), value, np.float32)}


def test_selection_returns_the_candidate_with_the_highest_mean_return() -> None:
    fam = StubFamily()
    candidates = {7: [_cand(0.1), _cand(0.9), _cand(0.5)], 3: [_cand(0.7), _cand(-0.2), _cand(0.3)]}
    built: list[int] = []

    def make(env_prompts: list[dict[str, np.ndarray]]) -> PromptValuePolicy:
        built.append(len(env_prompts))
        return PromptValuePolicy(env_prompts)

    sel = select_prompts(fam, [7, 3], candidates, make, episodes=2, seed=5)
    assert sel.index == {7: 1, 3: 0}
    assert sel.chosen[7] is candidates[7][1] and sel.chosen[3] is candidates[3][0]
    np.testing.assert_allclose(sel.scores[7], [0.4, 3.6, 2.0], rtol=1e-5)  # 4 steps × value
    np.testing.assert_allclose(sel.scores[3], [2.8, -0.8, 1.2], rtol=1e-5)
    assert sel.online_episodes == 2 * 3 * 2
    assert built == [12], "one batched rollout: tasks × candidates × episodes envs"
    assert fam.made == [7] * 6 + [3] * 6


def test_selection_needs_equal_candidate_counts_and_a_budget() -> None:
    with pytest.raises(ValueError):
        select_prompts(StubFamily(), [0, 1], {0: [_cand(0)], 1: [_cand(0), _cand(1)]}, PromptValuePolicy, 1, 0)
    with pytest.raises(ConfigError, match="select_episodes"):
        select_prompts(StubFamily(), [0], {0: [_cand(0)]}, PromptValuePolicy, 0, 0)


def test_candidates_use_distinct_prompt_episodes_while_they_last() -> None:
    eps = make_episodes([2], n_eps=3, T=10)[2]
    rng = np.random.default_rng(0)
    cands = draw_candidates(eps, 3, 4, rng)
    # observation 0 encodes task*1000 + episode*100 + t
    assert sorted({int(c["states"][-1, 0]) // 100 % 10 for c in cands}) == [0, 1, 2]
    assert len(draw_candidates(eps, 7, 4, rng)) == 7


def test_evaluate_run_with_selection_reports_the_budget(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    eps = make_episodes(list(range(50)), n_eps=2, T=20, obs_dim=2, act_dim=2)
    monkeypatch.setattr(loop, "load_episodes", lambda d, f, q, ts, r=1.0: {t: eps[t] for t in ts})
    monkeypatch.setattr(loop, "load_prompts", lambda d, f, ts: {t: eps[t] for t in ts})
    monkeypatch.setattr(evaluate, "load_prompts", lambda d, f, ts: {t: eps[t] for t in ts})
    cfg = make_config(overrides=[
        f"runs_dir={tmp_path}", "name=r", "train.steps=1", "train.batch_per_task=1", "model.variant=edt",
        "model.backbone.n_layer=1", "model.backbone.hidden=24", "model.backbone.n_head=3", "model.context_len=4",
        "model.prompt_len=2",
    ])
    run = loop.train(cfg, progress=False)
    seen: list[tuple[int, int, str]] = []
    real = evaluate.run_batched

    def spy(family, tasks, episodes, policy, seed, **kw):  # noqa: ANN001, ANN202
        seen.append((len(tasks) * episodes, seed, type(policy).__name__))
        return real(family, tasks, episodes, policy, seed, **kw)

    monkeypatch.setattr(evaluate, "run_batched", spy)
    monkeypatch.setattr(prompt_selection, "run_batched", spy)
    ecfg = make_config(overrides=["eval.prompt=select", "eval.select_candidates=3", "eval.select_episodes=2",
                                  "eval.episodes=1", "eval.seeds=[4]"]).eval
    res = evaluate.evaluate_run(run, ecfg, device="cpu")
    assert res["online_episodes_used"] == 5 * 3 * 2 and res["online_episodes_per_task"] == 6
    assert res["prompt"] == "select" and res["variant"] == "edt"
    assert set(res["seeds"][0]["selected"]) == set(range(45, 50))
    # eval.fast (the default) gives EDTPolicy's exact KV-cached twin
    assert seen == [(30, 4 + SELECT_SEED_OFFSET, "FastEDTPolicy"), (5, 4, "FastEDTPolicy")]
    saved = json.loads((run / "eval" / "last_select.json").read_text())
    assert saved["mean"] == res["mean"] and np.isfinite(res["mean"])
