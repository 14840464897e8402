"""Smoke tests: collect -> train -> eval through the CLI on every MuJoCo / Meta-World family.

Each family runs from its CPU preset (``configs/cpu/<family>.yaml``) with the tiniest budgets
and its task lists cut to a few ids (a copy of the family with shorter ``train_tasks`` /
``test_tasks`` stands in for it while the test runs). Also: ``eval.vector_env=async`` steps
the same episodes as ``sync``, with ended envs masked out.
"""

from __future__ import annotations

import copy
import json
import math
from collections.abc import Iterator
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch

import lpdt.envs
from lpdt.cli import main
from lpdt.envs import get_family
from lpdt.envs.base import TaskFamily
from lpdt.envs.rollout import run_batched

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "cpu"
#: family -> (optional module it needs, training task ids, test task ids) of the cut-down family
FAMILIES = {
    "cheetah_vel": ("mujoco", [0], [45]),
    "cheetah_dir": ("mujoco", [0, 1], [0, 1]),  # its own split: both tasks train and test
    "ant_dir": ("mujoco", [0], [45]),
    "reach": ("metaworld", [0], [15]),
}
TINY_COLLECT = ["collect.sac_steps=40", "collect.learning_starts=20", "collect.checkpoint_every=20",
                "collect.batch_size=16", "collect.hidden=16", "collect.episodes=2", "collect.prompt_episodes=1",
                "collect.checkpoint_eval_episodes=1", "collect.qualities=[expert]", "collect.executor=serial",
                "collect.references=false"]  # random-policy references take minutes on Meta-World
TINY_TRAIN = ["train.steps=2", "train.batch_per_task=1", "train.warmup_steps=1", "train.log_every=1",
              "train.ckpt_every=2", "model.backbone.n_layer=1", "model.backbone.hidden=16", "model.context_len=4",
              "model.prompt_len=2", "device=cpu", "eval.episodes=1", "eval.seeds=[0]"]  # the run's own evaluation


@pytest.fixture
def one_thread() -> Iterator[None]:
    """One torch thread while the test runs (tiny models; other jobs may share the cores)."""
    old = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(old)


def small_family(monkeypatch: pytest.MonkeyPatch, name: str, train: list[int], test: list[int]) -> TaskFamily:
    """Make ``get_family(name)`` return a copy of the family with only these task ids, for this test."""
    fam = copy.copy(get_family(name))
    fam.train_tasks, fam.test_tasks = list(train), list(test)
    monkeypatch.setitem(lpdt.envs._CACHE, name, fam)
    return fam


@pytest.mark.slow
@pytest.mark.parametrize("name", list(FAMILIES))
def test_collect_train_eval_on_family(name: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                      one_thread: None) -> None:
    module, train, test = FAMILIES[name]
    pytest.importorskip(module)
    fam = small_family(monkeypatch, name, train, test)
    preset = str(CONFIGS / f"{name}.yaml")
    dirs = [f"data_dir={tmp_path / 'data'}", f"runs_dir={tmp_path / 'runs'}"]
    tasks = sorted(set(train) | set(test))
    assert main(["collect", "-c", preset, *dirs, f"collect.tasks={tasks}", *TINY_COLLECT]) == 0
    assert main(["train", "-c", preset, *dirs, "name=smoke", *TINY_TRAIN]) == 0
    run = tmp_path / "runs" / "smoke"
    assert main(["eval", str(run)]) == 0
    res = json.loads((run / "eval" / "last.json").read_text())
    assert res["family"] == name and res["tasks"] == test and res["target"] == fam.eval_target
    per_task = res["seeds"][0]["per_task"]
    assert sorted(int(t) for t in per_task) == test
    assert all(math.isfinite(v) for v in per_task.values()) and math.isfinite(res["mean"])


class FixedPolicy:
    """The same action in every env at every step; records the rewards it is shown."""

    def __init__(self, action: list[float]) -> None:
        self.action = np.asarray(action, np.float32)
        self.seen: list[np.ndarray] = []

    def reset(self, n: int) -> None:
        self.n = n

    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        return np.tile(self.action, (self.n, 1))

    def observe(self, rewards: np.ndarray) -> None:
        self.seen.append(rewards.copy())


@pytest.mark.slow
def test_async_vector_env_gives_the_same_returns_as_sync_on_cheetah_vel(one_thread: None) -> None:
    pytest.importorskip("mujoco")
    fam = get_family("cheetah_vel")
    action = [0.5, -0.3, 0.2, 0.1, -0.4, 0.6]
    sync = run_batched(fam, [45, 47], 2, FixedPolicy(action), seed=3)
    par = run_batched(fam, [45, 47], 2, FixedPolicy(action), seed=3, vector_env="async")
    assert sync.returns.shape == par.returns.shape == (2, 2)
    np.testing.assert_array_equal(par.returns, sync.returns)
    assert not np.allclose(sync.returns[0], sync.returns[1])  # the two tasks differ


class _EndsEarly(TaskFamily):
    """point_robot whose task t ends after 3 (t + 1) steps: ends at different times."""

    name, env_id, obs_dim, act_dim, max_episode_steps = "ends_early", "lpdt/PointRobot-v0", 2, 2, 20
    rtg_scale, eval_target, train_tasks, test_tasks = 10.0, 0.0, [0, 1, 2], [0, 1, 2]

    def task_params(self, task_id: int) -> dict[str, list[float]]:
        return get_family("point_robot").task_params(task_id)

    def make_env(self, task_id: int, **kwargs: object) -> gym.Env:
        env = get_family("point_robot").make_env(task_id)
        return gym.wrappers.TimeLimit(env, max_episode_steps=3 * (task_id + 1))


def test_ended_envs_are_masked_out_in_sync_and_async() -> None:
    fam = _EndsEarly()
    pols = {mode: FixedPolicy([0.05, 0.02]) for mode in ("sync", "async")}
    res = {mode: run_batched(fam, [0, 1, 2], 1, pol, seed=0, vector_env=mode) for mode, pol in pols.items()}
    np.testing.assert_allclose(res["async"].returns, res["sync"].returns, rtol=1e-6)
    for pol in pols.values():
        seen = np.stack(pol.seen)  # [steps, envs]
        assert len(seen) == 9  # stops when the last env ends
        assert (seen[3:, 0] == 0).all() and (seen[6:, 1] == 0).all() and (seen[:, 2] != 0).all()
        assert (seen[:3] != 0).all()
    with pytest.raises(ValueError, match="vector_env"):
        run_batched(fam, [0], 1, FixedPolicy([0.0, 0.0]), seed=0, vector_env="threads")
