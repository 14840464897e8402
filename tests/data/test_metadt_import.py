"""Meta-DT import and task-parameter checks, with small hand-made files in Meta-DT's layout.

Layout: ``<Env>/task_goals.npy`` (or ``.pkl``), ``<Env>/<quality>/dataset_task_{i}.pkl`` (a pickled
OrderedDict of flat arrays, cut every max_episode_steps rows) and ``<Env>/<quality>/task_info.json``.
"""

from __future__ import annotations

import json
import pickle
from collections import OrderedDict
from pathlib import Path

import numpy as np
import pytest

from lpdt.config import CollectConfig, to_dict
from lpdt.data import storage as st
from lpdt.data.metadt_import import import_metadt_pickle
from lpdt.envs import get_family
from lpdt.errors import ConfigError, DataError

FAM = "point_robot"


def metadt_tree(tmp_path: Path, n_eps: int = 3, keys: str = "observations", seed: int = 0) -> tuple[Path, np.ndarray]:
    """``PointRobot-v0/task_goals.npy`` + ``PointRobot-v0/expert/dataset_task_6.pkl``; returns (pickle, goals)."""
    rng = np.random.default_rng(seed)
    root = tmp_path / "PointRobot-v0"
    (root / "expert").mkdir(parents=True)
    goals = rng.uniform(-1, 1, size=(50, 2))
    np.save(root / "task_goals.npy", goals)
    n = 20 * n_eps
    obs = rng.normal(size=(n, 2)).astype(np.float32)
    nxt = np.concatenate([obs[1:], rng.normal(size=(1, 2))]).astype(np.float32)
    done = np.zeros(n, bool)
    mask = np.ones(n, bool)
    if keys == "observations":
        data = OrderedDict(observations=obs, actions=rng.uniform(-0.1, 0.1, (n, 2)), rewards=rng.normal(size=n),
                           next_observations=nxt, terminals=done, masks=mask)
    else:  # cheetah_dir medium's spelling
        data = OrderedDict(states=obs, actions=rng.uniform(-0.1, 0.1, (n, 2)), rewards=rng.normal(size=n),
                           next_states=nxt, dones=done)
    src = root / "expert" / "dataset_task_6.pkl"
    src.write_bytes(pickle.dumps(data))
    return src, goals


@pytest.mark.parametrize("keys", ["observations", "states"])
def test_flat_pickle_imports_under_the_files_goals(tmp_path: Path, keys: str) -> None:
    src, goals = metadt_tree(tmp_path, keys=keys)
    fam = get_family(FAM, tasks_file=src.parent.parent / "task_goals.npy")
    with pytest.warns(UserWarning, match="pickle"):
        import_metadt_pickle(src, tmp_path / "data", fam, 6, "expert")  # finds ../task_goals.npy
    got = st.load_episodes(tmp_path / "data", fam, "expert", [6])[6]
    raw = pickle.loads(src.read_bytes())
    assert [len(e) for e in got] == [20, 20, 20]
    np.testing.assert_array_equal(got[1].observations, raw[keys][20:40])
    np.testing.assert_array_equal(got[0].last_observation, raw["next_" + keys][19])
    info = st.dataset_info(tmp_path / "data", FAM, 6, "expert")
    assert info["goals_file"].endswith("task_goals.npy") and len(info["goals_sha256"]) == 64
    np.testing.assert_allclose(info["task_params"]["goal"], goals[6])
    assert info["tasks_file"]["path"] == str((src.parent.parent / "task_goals.npy").absolute())


def test_goal_mismatch_missing_file_and_wrong_count(tmp_path: Path) -> None:
    src, goals = metadt_tree(tmp_path)
    seeded = get_family(FAM)
    with pytest.raises(DataError, match=r"gives task 6 the parameters .* but family 'point_robot' has .*family_tasks="):
        import_metadt_pickle(src, tmp_path / "data", seeded, 6, "expert")  # lpdt's seeded goal is not Meta-DT's
    assert st.dataset_info(tmp_path / "data", FAM, 6, "expert") is None  # nothing written
    # task_info.json beside the pickle wins over ../task_goals.npy; its goal 6 is off by 1e-3 here
    info = {f"task {i}": {"goal": list(g + (1e-3 if i == 6 else 0.0)), "return_scale": [-9.0, -1.0]}
            for i, g in enumerate(goals)}
    (src.parent / "task_info.json").write_text(json.dumps(info))
    fam = get_family(FAM, tasks_file=src.parent.parent / "task_goals.npy")
    with pytest.raises(DataError, match="task_info.json gives task 6"):
        import_metadt_pickle(src, tmp_path / "data", fam, 6, "expert")
    info["task 6"]["goal"] = list(goals[6] + 5e-7)  # within the 1e-6 tolerance
    (src.parent / "task_info.json").write_text(json.dumps(info))
    with pytest.warns(UserWarning, match="pickle"):
        import_metadt_pickle(src, tmp_path / "data", fam, 6, "expert")
    np.save(tmp_path / "short.npy", goals[:20])
    with pytest.raises(ConfigError, match="has 20 tasks but family 'point_robot' has 50"):
        import_metadt_pickle(src, tmp_path / "data", fam, 6, "expert", goals_file=tmp_path / "short.npy")
    (src.parent / "task_info.json").unlink()
    (src.parent.parent / "task_goals.npy").unlink()
    with pytest.raises(DataError, match="no Meta-DT task file"):
        import_metadt_pickle(src, tmp_path / "data", fam, 6, "expert")


def test_pickled_task_goals_list_of_dicts_and_prompt_trajectories(tmp_path: Path) -> None:
    pytest.importorskip("mujoco")
    root = tmp_path / "HalfCheetahVel-v0"
    (root / "prompt").mkdir(parents=True)
    vels = np.linspace(0.1, 2.9, 50)
    (root / "task_goals.pkl").write_bytes(pickle.dumps([{"velocity": v} for v in vels]))
    rng = np.random.default_rng(0)
    trajs = [{"observations": rng.normal(size=(200, 20)), "actions": rng.uniform(-1, 1, (200, 6)),
              "rewards": rng.normal(size=200), "next_observations": rng.normal(size=(200, 20))} for _ in range(2)]
    src = root / "prompt" / "dataset_task_prompt46.pkl"
    src.write_bytes(pickle.dumps(trajs))
    with pytest.warns(UserWarning, match="pickle"):
        fam = get_family("cheetah_vel", tasks_file=root / "task_goals.pkl")
        import_metadt_pickle(src, tmp_path / "data", fam, 46, "prompt")
    got = st.load_prompts(tmp_path / "data", fam, [46])[46]
    assert len(got) == 2 and got[0].observations.shape == (200, 20)
    assert st.dataset_info(tmp_path / "data", "cheetah_vel", 46, "prompt")["task_params"] == {"velocity": vels[46]}


def test_data_of_other_task_params_is_a_data_error(tmp_path: Path) -> None:
    src, goals = metadt_tree(tmp_path)
    filed = get_family(FAM, tasks_file=src.parent.parent / "task_goals.npy")
    eps = [st.Episode(np.zeros((20, 2), np.float32), np.zeros((20, 2), np.float32), np.zeros(20, np.float32), 3)]
    path = st.write_task_dataset(tmp_path, filed, 3, "expert", eps)
    seeded = get_family(FAM)
    with pytest.raises(DataError, match=r"dataset lpdt/point_robot/task-03-expert-v0 was collected for other task "
                                        r"parameters .*family_tasks=.*task_goals.npy"):
        st.load_episodes(tmp_path, seeded, "expert", [3])
    assert len(st.load_episodes(tmp_path, filed, "expert", [3])[3]) == 1
    assert len(st.load_episodes(tmp_path, FAM, "expert", [3])[3]) == 1  # by name: no family to compare with
    st.write_manifest(tmp_path, filed, to_dict(CollectConfig()))
    st.check_task_params(tmp_path, filed)
    with pytest.raises(DataError, match=r"the data in .* other task parameters .*task 0"):
        st.check_task_params(tmp_path, seeded)
    manifest = st.read_manifest(tmp_path, FAM)
    assert manifest["family"]["tasks_file"]["sha256"] == filed.tasks_sha256
    np.testing.assert_allclose(manifest["family"]["task_params"]["3"]["goal"], goals[3])
    import minari  # the dataset's own env spec carries the file's goal

    with st.minari_datasets_path(st.minari_root(tmp_path, FAM)):
        env = minari.load_dataset(st.dataset_id(FAM, 3, "expert")).recover_environment()
    np.testing.assert_allclose(env.unwrapped.goal, goals[3])
    assert path.is_dir()
