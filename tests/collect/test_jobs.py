"""The stages of a collection job: reuse or retrain SAC checkpoints, the printed choice, task params."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import lpdt.collect.jobs as jobs
from lpdt.collect.pipeline import collect
from lpdt.config import make_config, to_dict
from lpdt.envs import family_from_config, get_family
from lpdt.errors import DataError

TINY = ["collect.sac_steps=40", "collect.checkpoint_every=20", "collect.episodes=2", "collect.prompt_episodes=1",
        "collect.learning_starts=20", "collect.batch_size=16", "collect.hidden=16",
        "collect.checkpoint_eval_episodes=1", "collect.executor=serial", "collect.qualities=[expert]"]


def tiny(tmp_path: Path, *extra: str):
    return make_config(overrides=[f"data_dir={tmp_path}", "collect.tasks=[2]", *TINY, *extra])


def trained(tmp_path: Path, capsys: pytest.CaptureFixture) -> tuple:
    """One task's SAC checkpoint file, made by :func:`jobs.train_sac`; returns (cfg, fam, fp, path)."""
    cfg = tiny(tmp_path)
    fam = family_from_config(cfg)
    fp = jobs.fingerprint(to_dict(cfg.collect), 40)
    jobs.train_sac(cfg, fam, [2], 40, fp, {2: ["expert"]})
    capsys.readouterr()
    return cfg, fam, fp, jobs.checkpoint_path(tmp_path, fam.name, 2)


def test_choice_is_printed_one_line_per_task(capsys: pytest.CaptureFixture) -> None:
    scores = {7: {200: -20.0, 400: -9.1, 600: -5.2}, 12: {200: -3.0, 400: -3.0, 600: -3.0}}
    med, exp = jobs.choose_medium_expert(scores, 0.5)
    assert (med, exp) == ({7: 400, 12: 200}, {7: 600, 12: 200})
    assert capsys.readouterr().out.splitlines() == [
        "task 07: medium step 400 (-9.1), expert step 600 (-5.2)",
        "task 12: medium step 200 (-3.0), expert step 200 (-3.0)",
    ]
    lines: list[str] = []
    jobs.choose_medium_expert({3: {10: 1.0, 20: 2.0}}, 1.0, report=lines.append)
    assert lines == ["task 03: medium step 20 (2.0), expert step 20 (2.0)"]
    # past FOLD_TASKS tasks (Ant-dir's 50), one summary line instead of a line per task
    many = {t: {100: -1.0 - t, 200: 1.0 + t} for t in range(jobs.FOLD_TASKS + 4)}
    lines.clear()
    med, exp = jobs.choose_medium_expert(many, 0.5, report=lines.append)
    assert set(exp.values()) == {200} and len(lines) == 1
    assert lines[0].startswith("tasks 00-11 (12): expert steps 200-200 (scores 1.0 to 12.0), medium steps ")
    assert lines[0].endswith("; per task: lpdt data info")


def test_corrupt_checkpoint_is_reported_and_retrained(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    cfg, fam, fp, path = trained(tmp_path, capsys)
    path.write_bytes(b"not a safetensors file")
    cks = jobs.train_sac(cfg, fam, [2], 40, fp, {2: ["expert"]})
    out = capsys.readouterr().out
    assert f"dropping SAC checkpoint {path}" in out and "unreadable" in out and "retraining" in out
    assert cks[2].steps == [20, 40]
    assert jobs.load_task_checkpoints(path).meta["fingerprint"] == fp  # the file was rewritten


def test_other_settings_or_task_params_drop_a_checkpoint_and_say_which(tmp_path: Path,
                                                                       capsys: pytest.CaptureFixture) -> None:
    _, fam, fp, path = trained(tmp_path, capsys)
    lines: list[str] = []
    assert jobs._load_valid(path, fp, fam.task_params(2), report=lines.append) is not None and lines == []
    assert jobs._load_valid(path, {**fp, "episodes": 5, "lr": 1e-3}, report=lines.append) is None
    assert "other settings (episodes: 2 -> 5; lr: 0.0003 -> 0.001)" in lines[-1]
    assert jobs._load_valid(path, fp, {"goal": [0.5, 0.5]}, report=lines.append) is None
    assert "made for task parameters" in lines[-1] and "[0.5, 0.5]" in lines[-1]


def test_a_programming_error_while_loading_propagates(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = tmp_path / "task-02.safetensors"
    path.write_bytes(b"anything")

    def broken(p: Path) -> None:
        raise TypeError("a bug, not a bad file")

    monkeypatch.setattr(jobs, "load_task_checkpoints", broken)
    with pytest.raises(TypeError, match="a bug"):
        jobs._load_valid(path, {})
    monkeypatch.undo()
    with pytest.raises(DataError, match="unreadable"):  # the real loader: a bad file is a DataError
        jobs.load_task_checkpoints(path)


def test_collecting_into_data_of_other_task_params_is_a_data_error(tmp_path: Path,
                                                                   capsys: pytest.CaptureFixture) -> None:
    goals = tmp_path / "task_goals.npy"
    np.save(goals, np.random.default_rng(2).uniform(-1, 1, (50, 2)))
    collect(tiny(tmp_path / "data", f"family_tasks={goals}"), progress=False)
    out = capsys.readouterr().out
    assert "task 02: medium step " in out  # the per-task choice, printed as the collection goes
    m = jobs.checkpoint_path(tmp_path / "data", "point_robot", 2)
    filed = get_family("point_robot", tasks_file=goals)
    assert jobs.load_task_checkpoints(m).meta["task_params"] == filed.task_params(2)
    with pytest.raises(DataError, match=r"collected for task parameters .* but the family now has"):
        collect(tiny(tmp_path / "data"), progress=False)


def test_every_rollout_of_a_collection_gets_its_max_envs_and_noise(monkeypatch: pytest.MonkeyPatch) -> None:
    """``collect.max_envs`` (memory: the envs open at once) and ``collect.rollout_noise`` reach the batched
    rollout of every quality, the prompt set and the checkpoint scoring."""
    from lpdt.config import CollectConfig

    calls = []

    class Ck:
        steps = [10]
        actor = {10: None}
        episodes: list = []

        def policy(self, step):
            return step

    def fake_rollout(pol, fam, tasks, n, deterministic, seeds, envs, noise_scale=1.0, max_envs=None):
        calls.append({"n": n, "deterministic": deterministic, "noise_scale": noise_scale, "max_envs": max_envs})
        return [[type("E", (), {"ret": 0.0})()] * n for _ in tasks]

    monkeypatch.setattr(jobs, "rollout", fake_rollout)
    monkeypatch.setattr(jobs.Policy, "stack", staticmethod(lambda pols: pols))
    c = CollectConfig(max_envs=7, rollout_noise=0.5, episodes=4, prompt_episodes=2, mixed_expert_share=0.5, seed=3)
    cks = {0: Ck(), 1: Ck()}
    needed = {0: ["medium", "expert", "mixed", "prompt"], 1: ["expert", "prompt"]}
    got = jobs.roll_out(None, cks, {0: 10, 1: 10}, {0: 10, 1: 10}, [0, 1], needed, c, {})
    assert len(got["mixed"][0]) == 4 and len(got["expert"][1]) == 4
    assert len(calls) == 5 and all(k["max_envs"] == 7 and k["noise_scale"] == 0.5 for k in calls)
    calls.clear()
    jobs.score_checkpoints(None, cks, [0, 1], 2, 3, {}, max_envs=7)
    assert calls == [{"n": 2, "deterministic": True, "noise_scale": 1.0, "max_envs": 7}]
