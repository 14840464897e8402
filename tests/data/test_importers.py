"""Directory imports on small hand-made files in Meta-DT's and Prompt-DT's layouts (no downloads).

Meta-DT: ``PointRobot-v0/task_goals.npy`` + ``PointRobot-v0/expert/dataset_task_{i}.pkl`` (a flat dict of
arrays) + ``.../dataset_task_prompt{i}.pkl`` (a list of trajectory dicts). Prompt-DT: ``data/point_robot/
point_robot-{i}-expert.pkl`` and ``point_robot-{i}-prompt-expert.pkl`` (lists of trajectory dicts), task files
``config/point_robot/config_point_robot_task{i}.pkl`` (a one-element list of a parameter dict).
"""

from __future__ import annotations

import pickle
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest

from lpdt.data import storage as st
from lpdt.data.importers import import_metadt_dir, import_promptdt_dir
from lpdt.envs import get_family
from lpdt.errors import ConfigError, DataError

FAM = "point_robot"
TASKS = (3, 47)


def trajectories(rng: np.random.Generator, n: int, T: int = 20) -> list[dict[str, np.ndarray]]:
    """Prompt-DT-style trajectory dicts of point_robot shape."""
    out = []
    for _ in range(n):
        obs = rng.normal(size=(T + 1, 2)).astype(np.float32)
        done = np.zeros(T, bool)
        done[-1] = True
        out.append({"observations": obs[:-1], "next_observations": obs[1:], "actions": rng.uniform(-0.1, 0.1, (T, 2)),
                    "rewards": rng.normal(size=T), "terminals": done})
    return out


def metadt_dir(root: Path, seed: int = 0) -> tuple[Path, np.ndarray, dict[int, dict]]:
    """Meta-DT's layout for tasks 3 and 47 (3 expert episodes flat, 2 prompt trajectories each)."""
    rng = np.random.default_rng(seed)
    env = root / "PointRobot-v0"
    (env / "expert").mkdir(parents=True)
    goals = rng.uniform(-1, 1, size=(50, 2))
    np.save(env / "task_goals.npy", goals)
    raw = {}
    for t in TASKS:
        n = 3 * 20
        data = OrderedDict(observations=rng.normal(size=(n, 2)).astype(np.float32),
                           actions=rng.uniform(-0.1, 0.1, (n, 2)), rewards=rng.normal(size=n),
                           next_observations=rng.normal(size=(n, 2)).astype(np.float32),
                           terminals=np.zeros(n, bool), masks=np.ones(n, bool))
        raw[t] = data
        (env / "expert" / f"dataset_task_{t}.pkl").write_bytes(pickle.dumps(data))
        (env / "expert" / f"dataset_task_prompt{t}.pkl").write_bytes(pickle.dumps(trajectories(rng, 2)))
    return env, goals, raw


def test_metadt_dir_imports_data_prompts_manifest_and_references(tmp_path: Path) -> None:
    src, goals, raw = metadt_dir(tmp_path / "src")
    fam = get_family(FAM, tasks_file=src / "task_goals.npy")
    data = tmp_path / "data"
    with pytest.warns(UserWarning, match="unpickling can execute arbitrary code"):
        res = import_metadt_dir(src, data, fam, "expert")
    assert res["tasks"] == [3, 47] and res["references"] == [3, 47]
    for t in TASKS:
        got = st.load_episodes(data, fam, "expert", [t])[t]
        assert [len(e) for e in got] == [20, 20, 20]
        np.testing.assert_array_equal(np.concatenate([e.observations for e in got]), raw[t]["observations"])
        np.testing.assert_allclose(np.concatenate([e.rewards for e in got]), raw[t]["rewards"], rtol=1e-6)
        assert len(st.load_prompts(data, fam, [t])[t]) == 2
    m = st.read_manifest(data, FAM)
    assert len(m["datasets"]) == 4 and m["imports"][-1]["format"] == "metadt"
    assert m["imports"][-1]["goals_file"] == str((src / "task_goals.npy").absolute())
    np.testing.assert_allclose(m["family"]["task_params"]["47"]["goal"], goals[47])
    ref = m["references"]
    assert ref["expert"]["3"] == pytest.approx(float(np.sum(raw[3]["rewards"])) / 3, rel=1e-5)
    st.verify_checksums(data, FAM)


def test_metadt_goal_mismatch_and_corrupt_file_write_nothing(tmp_path: Path) -> None:
    src, goals, _ = metadt_dir(tmp_path / "src")
    data = tmp_path / "data"
    with pytest.raises(DataError, match=r"task_goals.npy gives task 3 the parameters .*family_tasks="):
        import_metadt_dir(src, data, get_family(FAM), "expert")  # lpdt's seeded goals are not Meta-DT's
    assert not data.exists()
    fam = get_family(FAM, tasks_file=src / "task_goals.npy")
    blob = (src / "expert" / "dataset_task_47.pkl").read_bytes()
    (src / "expert" / "dataset_task_47.pkl").write_bytes(blob[: len(blob) // 2])  # truncated
    with pytest.warns(UserWarning, match="pickle"), pytest.raises(DataError, match=r"dataset_task_47.pkl"):
        import_metadt_dir(src, data, fam, "expert")
    assert st.dataset_info(data, FAM, 3, "expert") is None  # task 3 was fine, but nothing is written
    with pytest.raises(ConfigError, match="not a dataset quality"):
        import_metadt_dir(src, data, fam, "prompt")
    with pytest.raises(DataError, match="no Meta-DT data files"):
        import_metadt_dir(src, data, fam, "medium")


def promptdt_dirs(root: Path, goal_of: dict[int, list[float]], seed: int = 1) -> tuple[Path, Path, dict]:
    """``data/point_robot/`` and ``config/point_robot/`` in Prompt-DT's layout for tasks 3 and 47."""
    rng = np.random.default_rng(seed)
    data, cfg = root / "data" / "point_robot", root / "config" / "point_robot"
    data.mkdir(parents=True)
    cfg.mkdir(parents=True)
    raw = {}
    for t in TASKS:
        raw[t] = trajectories(rng, 3)
        (data / f"point_robot-{t}-expert.pkl").write_bytes(pickle.dumps(raw[t]))
        (data / f"point_robot-{t}-prompt-expert.pkl").write_bytes(pickle.dumps(trajectories(rng, 1)))
        (cfg / f"config_point_robot_task{t}.pkl").write_bytes(pickle.dumps([{"goal": goal_of[t]}]))
    return data, cfg, raw


def test_promptdt_dir_with_task_check(tmp_path: Path) -> None:
    fam = get_family(FAM)
    src, cfg, raw = promptdt_dirs(tmp_path, {t: fam.task_params(t)["goal"] for t in TASKS})
    out = tmp_path / "out"
    with pytest.warns(UserWarning, match="unpickling"):
        res = import_promptdt_dir(src, out, fam, "expert", tasks_dir=cfg)
    assert [(t, q, n) for t, q, n in res["datasets"]] == [(3, "expert", 3), (47, "expert", 3), (3, "prompt", 1),
                                                          (47, "prompt", 1)]
    got = st.load_episodes(out, fam, "expert", [47])[47]
    for e, r in zip(got, raw[47], strict=True):
        np.testing.assert_array_equal(e.observations, r["observations"])
        np.testing.assert_array_equal(e.last_observation, r["next_observations"][-1])
        np.testing.assert_allclose(e.actions, r["actions"], rtol=1e-6)
        assert e.terminated
    m = st.read_manifest(out, FAM)
    assert m["imports"][-1]["env"] == "point_robot" and m["imports"][-1]["tasks_checked"] is True
    assert set(m["references"]["random"]) == {"3", "47"}


def test_promptdt_goal_mismatch_corrupt_file_and_two_envs(tmp_path: Path) -> None:
    fam = get_family(FAM)
    goals = {t: fam.task_params(t)["goal"] for t in TASKS}
    goals[47] = [goals[47][0] + 1e-3, goals[47][1]]
    src, cfg, _ = promptdt_dirs(tmp_path, goals)
    out = tmp_path / "out"
    with pytest.warns(UserWarning), pytest.raises(DataError, match=r"config_point_robot_task47.pkl gives task 47"):
        import_promptdt_dir(src, out, fam, "expert", tasks_dir=cfg)
    assert not out.exists()
    (src / "point_robot-3-expert.pkl").write_bytes(b"not a pickle at all")
    with pytest.warns(UserWarning) as seen, pytest.raises(DataError, match="point_robot-3-expert.pkl"):
        import_promptdt_dir(src, out, fam, "expert")
    said = [str(w.message) for w in seen]
    assert any("unpickling can execute" in w for w in said) and any("were not checked" in w for w in said)
    assert not out.exists()
    bad = trajectories(np.random.default_rng(2), 2)
    bad[1]["observations"] = np.zeros((20, 3))  # another family's observations
    (src / "point_robot-3-expert.pkl").write_bytes(pickle.dumps(bad))
    with pytest.warns(UserWarning), pytest.raises(DataError, match=r"point_robot-3-expert.pkl: episode 1 has "
                                                                   r"observations \(20, 3\).*\[T, 2\]"):
        import_promptdt_dir(src, out, fam, "expert")
    assert not out.exists()
    (src / "cheetah_vel-3-expert.pkl").write_bytes(pickle.dumps([]))
    with pytest.raises(ConfigError, match=r"several environments \(cheetah_vel, point_robot\).*--env"):
        import_promptdt_dir(src, out, fam, "expert")
