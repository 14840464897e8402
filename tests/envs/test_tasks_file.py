"""Task parameters from files in Meta-DT's layout (config ``family_tasks``), hand-made in a tmp dir."""

from __future__ import annotations

import json
import pickle
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

from lpdt.config import make_config
from lpdt.envs import family_from_config, get_family
from lpdt.envs.point_robot import point_robot_goals
from lpdt.envs.tasks_file import first_mismatch, same_params
from lpdt.errors import ConfigError


def goals_npy(tmp_path: Path, n: int = 50, seed: int = 3) -> tuple[Path, np.ndarray]:
    """Meta-DT's ``task_goals.npy``: float goals [n, 2], not lpdt's seeded ones."""
    goals = np.random.default_rng(seed).uniform(-1, 1, size=(n, 2))
    path = tmp_path / "task_goals.npy"
    np.save(path, goals)
    return path, goals


def test_npy_goals_reach_the_family_the_env_and_its_spec(tmp_path: Path) -> None:
    path, goals = goals_npy(tmp_path)
    fam = get_family("point_robot", tasks_file=path)
    assert fam.task_params(7) == {"goal": [float(goals[7, 0]), float(goals[7, 1])]}
    assert not np.allclose(goals[7], point_robot_goals()[7])  # really other tasks than the seeded ones
    env = fam.make_env(7)
    np.testing.assert_allclose(env.unwrapped.goal, goals[7])
    assert env.spec.kwargs["goal"] == fam.task_params(7)["goal"]  # what recover_environment() rebuilds from
    rebuilt = gym.make(env.spec)
    np.testing.assert_allclose(rebuilt.unwrapped.goal, goals[7])
    desc = fam.describe()
    assert desc["task_params"]["49"] == fam.task_params(49)
    assert desc["tasks_file"]["path"] == str(path.absolute()) and len(desc["tasks_file"]["sha256"]) == 64
    seeded = get_family("point_robot")
    assert seeded.tasks_source() is None and seeded.task_params(7)["goal"] == list(point_robot_goals()[7])
    assert first_mismatch(seeded.describe()["task_params"], fam) == (0, seeded.task_params(0), fam.task_params(0))
    assert first_mismatch(desc["task_params"], fam) is None


def test_task_info_json_and_our_own_json_list(tmp_path: Path) -> None:
    _, goals = goals_npy(tmp_path)
    info = {f"task {i}": {"goal": list(g), "return_scale": [-20.0, -3.0]} for i, g in enumerate(goals)}
    (tmp_path / "task_info.json").write_text(json.dumps(info))
    a = get_family("point_robot", tasks_file=tmp_path / "task_info.json")
    own = [{"goal": list(g)} for g in goals]
    (tmp_path / "tasks.json").write_text(json.dumps(own))
    b = get_family("point_robot", tasks_file=tmp_path / "tasks.json")
    for t in (0, 33, 49):
        assert same_params(a.task_params(t), {"goal": list(goals[t])})
        assert a.task_params(t) == b.task_params(t)
    del info["task 3"]
    (tmp_path / "task_info.json").write_text(json.dumps(info))
    with pytest.raises(ConfigError, match="missing 'task 3'"):
        get_family("point_robot", tasks_file=tmp_path / "task_info.json")


def test_config_field_flows_to_the_family(tmp_path: Path) -> None:
    path, goals = goals_npy(tmp_path)
    cfg = make_config(overrides=[f"family_tasks={path}"])
    assert cfg.family_tasks == str(path)
    np.testing.assert_allclose(family_from_config(cfg).task_params(45)["goal"], goals[45])
    assert family_from_config(make_config()).tasks_source() is None


def test_wrong_number_of_tasks_and_bad_files_are_config_errors(tmp_path: Path) -> None:
    path, _ = goals_npy(tmp_path, n=49)
    with pytest.raises(ConfigError, match=r"has 49 tasks but family 'point_robot' has 50"):
        get_family("point_robot", tasks_file=path)
    with pytest.raises(ConfigError, match="not found"):
        get_family("point_robot", tasks_file=tmp_path / "nope.npy")
    np.save(tmp_path / "flat.npy", np.zeros(50))
    with pytest.raises(ConfigError, match=r"needs 2 numbers for 'goal'"):
        get_family("point_robot", tasks_file=tmp_path / "flat.npy")
    (tmp_path / "wrong.json").write_text(json.dumps([{"velocity": 1.0}] * 50))
    with pytest.raises(ConfigError, match=r"needs 'goal'"):
        get_family("point_robot", tasks_file=tmp_path / "wrong.json")
    (tmp_path / "goals.txt").write_text("0 0")
    with pytest.raises(ConfigError, match="unknown format"):
        get_family("point_robot", tasks_file=tmp_path / "goals.txt")


def _pickle(path: Path, obj: object) -> Path:
    path.write_bytes(pickle.dumps(obj))
    return path


def test_pickled_lists_of_dicts_of_the_mujoco_families(tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    vel = _pickle(tmp_path / "vel.pkl", [{"velocity": 0.06 * i} for i in range(50)])
    with pytest.warns(UserWarning, match="pickle"):
        fam = get_family("cheetah_vel", tasks_file=vel)
    assert fam.task_params(10) == {"velocity": pytest.approx(0.6)}
    assert fam.make_env(10).unwrapped.target_velocity == pytest.approx(0.6)
    ant = _pickle(tmp_path / "ant.pkl", [{"goal": np.float64(0.1 * i)} for i in range(50)])  # Meta-DT's key
    with pytest.warns(UserWarning, match="pickle"):
        fam = get_family("ant_dir", tasks_file=ant)
    assert fam.task_params(5) == {"angle": pytest.approx(0.5)}
    assert fam.make_env(5).unwrapped.angle == pytest.approx(0.5)
    d2 = _pickle(tmp_path / "dir2.pkl", [{"direction": -1}, {"direction": 1}])
    with pytest.warns(UserWarning, match="pickle"):
        fam = get_family("cheetah_dir", tasks_file=d2)
    assert fam.make_env(0).unwrapped.direction == -1.0
    d4 = _pickle(tmp_path / "dir4.pkl", [{"direction": d} for d in (1, -1, 1, -1)])  # Meta-DT's 4 tasks
    with pytest.warns(UserWarning, match="pickle"):
        fam = get_family("cheetah_dir", tasks_file=d4)  # its train 0-1 and test 2-3 are our two MDPs
    assert [fam.task_params(t) for t in fam.all_tasks] == [{"direction": 1.0}, {"direction": -1.0}]
    assert fam.make_env(1).unwrapped.direction == -1.0 and fam.tasks_source() is not None
    bad = _pickle(tmp_path / "dir4b.pkl", [{"direction": d} for d in (1, -1, -1, 1)])  # halves differ: not a repeat
    with pytest.warns(UserWarning, match="pickle"), pytest.raises(ConfigError, match="has 4 tasks.*has 2"):
        get_family("cheetah_dir", tasks_file=bad)


def test_meta_world_tasks_cannot_come_from_a_file(tmp_path: Path) -> None:
    pytest.importorskip("metaworld")
    (tmp_path / "tasks.json").write_text(json.dumps([{"goal": [0, 0, 0]}] * 20))
    with pytest.raises(ConfigError, match="not from a file"):
        get_family("reach", tasks_file=tmp_path / "tasks.json")
