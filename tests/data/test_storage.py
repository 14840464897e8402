"""The dataset contract: Minari round trip, atomic writes, ratio subsets, errors, manifest."""

from __future__ import annotations

import json
import os
import pickle
from pathlib import Path

import numpy as np
import pytest

from lpdt.config import CollectConfig, to_dict
from lpdt.data import storage as st
from lpdt.data.metadt_import import import_metadt_pickle
from lpdt.envs import get_family
from lpdt.envs.point_robot import point_robot_goals
from lpdt.errors import ConfigError, DataError

FAM = "point_robot"


def make_episodes(task: int, n: int, steps: int = 20, seed: int = 0) -> list[st.Episode]:
    rng = np.random.default_rng(seed)
    return [
        st.Episode(
            rng.normal(size=(steps, 2)).astype(np.float32),
            rng.uniform(-0.1, 0.1, size=(steps, 2)).astype(np.float32),
            rng.normal(size=steps).astype(np.float32),
            task,
            last_observation=rng.normal(size=2).astype(np.float32),
            seed=int(i),
        )
        for i in range(n)
    ]


@pytest.fixture
def fam():
    return get_family(FAM)


def assert_same(a: list[st.Episode], b: list[st.Episode]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_array_equal(x.observations, y.observations)
        np.testing.assert_array_equal(x.actions, y.actions)
        np.testing.assert_array_equal(x.rewards, y.rewards)
        np.testing.assert_array_equal(x.last_observation, y.last_observation)
        assert x.task_id == y.task_id and x.seed == y.seed
        assert y.observations.dtype == np.float32 and y.rewards.dtype == np.float32


def test_names_and_paths(tmp_path: Path) -> None:
    assert st.family_slug("ml1/reach-v3") == "ml1-reach-v3"
    assert st.dataset_id(FAM, 7, "expert") == "lpdt/point_robot/task-07-expert-v0"
    assert st.dataset_id("ml1/reach-v3", 3, "prompt") == "lpdt/ml1-reach-v3/task-03-prompt-v0"
    assert st.minari_root(tmp_path, "ml1/reach-v3") == tmp_path / "ml1-reach-v3" / "minari"
    with pytest.raises(ConfigError, match="quality"):
        st.dataset_id(FAM, 1, "great")


def test_round_trip(tmp_path: Path, fam) -> None:
    eps = make_episodes(3, 7)
    path = st.write_task_dataset(tmp_path, fam, 3, "expert", eps, {"checkpoint_step": 200})
    assert path == st.dataset_path(tmp_path, FAM, 3, "expert") and path.is_dir()
    got = st.load_episodes(tmp_path, FAM, "expert", [3])
    assert list(got) == [3]
    assert_same(eps, got[3])
    info = st.dataset_info(tmp_path, FAM, 3, "expert")
    assert info["checkpoint_step"] == 200 and info["n_episodes"] == 7
    assert info["task_params"] == fam.task_params(3)
    assert info["mean_return"] == pytest.approx(np.mean([e.ret for e in eps]))


def test_plain_minari_loads_and_recovers_env(tmp_path: Path, fam) -> None:
    import minari

    eps = make_episodes(5, 3)
    st.write_task_dataset(tmp_path, fam, 5, "medium", eps, {})
    os.environ["MINARI_DATASETS_PATH"] = "/somewhere/else"
    try:
        with st.minari_datasets_path(st.minari_root(tmp_path, FAM)):
            ds = minari.load_dataset(st.dataset_id(FAM, 5, "medium"))
            assert ds.total_episodes == 3 and ds.total_steps == 60
            first = next(ds.iterate_episodes())
            assert first.observations.shape == (21, 2)  # T + 1 with the final observation
            np.testing.assert_array_equal(first.observations[:-1], eps[0].observations)
            np.testing.assert_array_equal(first.actions, eps[0].actions)
            assert ds.storage.metadata["lpdt"]["quality"] == "medium"
            env = ds.recover_environment()
            np.testing.assert_allclose(env.unwrapped.goal, fam.task_params(5)["goal"])
            env.close()
        assert os.environ["MINARI_DATASETS_PATH"] == "/somewhere/else"  # restored
    finally:
        del os.environ["MINARI_DATASETS_PATH"]
    st.load_episodes(tmp_path, FAM, "medium", [5])
    assert "MINARI_DATASETS_PATH" not in os.environ


def test_failed_write_leaves_nothing(tmp_path: Path, fam, monkeypatch: pytest.MonkeyPatch) -> None:
    old = make_episodes(2, 3, seed=1)
    st.write_task_dataset(tmp_path, fam, 2, "expert", old, {})

    def boom(*a, **k):
        raise RuntimeError("simulated crash after the HDF5 file was written")

    monkeypatch.setattr(st, "sha256_file", boom)
    for task in (1, 2):  # a new dataset, and an overwrite of an existing one
        with pytest.raises(RuntimeError, match="simulated"):
            st.write_task_dataset(tmp_path, fam, task, "expert", make_episodes(task, 4), {})
    monkeypatch.undo()
    assert st.dataset_info(tmp_path, FAM, 1, "expert") is None
    with pytest.raises(DataError, match="no expert dataset for task 1"):
        st.load_episodes(tmp_path, FAM, "expert", [1])
    assert_same(old, st.load_episodes(tmp_path, FAM, "expert", [2])[2])  # the old one is intact
    fdir = st.family_dir(tmp_path, FAM)
    assert not list(fdir.glob(f"{st.TMP_PREFIX}*"))
    names = sorted(p.name for p in (st.minari_root(tmp_path, FAM) / "lpdt" / FAM).iterdir() if p.is_dir())
    assert names == ["task-02-expert-v0"]


def test_ratio_subsets_are_nested_prefixes(tmp_path: Path, fam) -> None:
    assert [st.ratio_count(100, r) for r in (1.0, 0.5, 0.1, 0.05, 0.01)] == [100, 50, 10, 5, 1]
    assert st.ratio_count(3, 0.01) == 1 and st.ratio_count(5, 0.5) == 3 and st.ratio_count(4, 1.0) == 4
    for bad in (0.0, -0.1, 1.5, True, "half"):
        with pytest.raises(ConfigError, match="ratio"):
            st.ratio_count(10, bad)
    with pytest.raises(ConfigError, match="ratio"):
        st.load_episodes(tmp_path, FAM, "expert", [0], ratio=0)
    eps = make_episodes(0, 21)
    st.write_task_dataset(tmp_path, fam, 0, "expert", eps, {})
    prev = None
    for r in (1.0, 0.5, 0.1, 0.05, 0.01):
        got = st.load_episodes(tmp_path, FAM, "expert", [0], ratio=r)[0]
        assert len(got) == st.ratio_count(21, r) >= 1
        assert_same(eps[: len(got)], got)
        if prev is not None:
            assert_same(prev[: len(got)], got)
        prev = got


def test_missing_dataset_names_the_command(tmp_path: Path) -> None:
    with pytest.raises(DataError) as e:
        st.load_episodes(tmp_path, FAM, "expert", [3])
    msg = str(e.value)
    assert "task 3" in msg and "expert" in msg and "point_robot" in msg
    assert "lpdt collect family=point_robot" in msg
    with pytest.raises(DataError, match="lpdt collect family=point_robot"):
        st.load_prompts(tmp_path, FAM, [45])


def test_corrupt_files_are_reported(tmp_path: Path, fam) -> None:
    path = st.write_task_dataset(tmp_path, fam, 4, "expert", make_episodes(4, 3), {})
    data = path / "data" / st.DATA_FILE
    raw = bytearray(data.read_bytes())
    raw[len(raw) // 2] ^= 0xFF
    data.write_bytes(bytes(raw))
    with pytest.raises(DataError, match="corrupt.*checksum.*delete the folder") as e:
        st.load_episodes(tmp_path, FAM, "expert", [4])
    assert "lpdt collect family=point_robot" in str(e.value)
    data.write_bytes(b"not an hdf5 file")  # unreadable, checksum skipped
    with pytest.raises(DataError, match="unreadable HDF5"):
        st.load_episodes(tmp_path, FAM, "expert", [4], verify=False)
    (path / "data" / st.META_FILE).write_text("{broken")
    with pytest.raises(DataError, match="corrupt"):
        st.load_episodes(tmp_path, FAM, "expert", [4])


def test_bad_episodes_are_rejected(tmp_path: Path, fam) -> None:
    ep = make_episodes(1, 1)[0]
    wrong = st.Episode(np.zeros((20, 3), np.float32), ep.actions, ep.rewards, 1)
    with pytest.raises(DataError, match=r"\[T, 2\]"):
        st.write_task_dataset(tmp_path, fam, 1, "expert", [wrong], {})
    with pytest.raises(DataError, match="task 2"):
        st.write_task_dataset(tmp_path, fam, 1, "expert", make_episodes(2, 1), {})


def test_manifest_and_checksums(tmp_path: Path, fam) -> None:
    with pytest.raises(DataError, match="no manifest"):
        st.read_manifest(tmp_path, FAM)
    for t in (0, 45):
        st.write_task_dataset(tmp_path, fam, t, "expert", make_episodes(t, 2), {"checkpoint_step": 40})
        st.write_task_dataset(tmp_path, fam, t, "prompt", make_episodes(t, 1), {})
    cfg = to_dict(CollectConfig())
    path = st.write_manifest(tmp_path, fam, cfg)
    m = json.loads(path.read_text())
    assert m == st.read_manifest(tmp_path, FAM)
    assert m["family"]["task_params"]["45"] == fam.task_params(45)
    assert m["splits"] == {"train": fam.train_tasks, "test": fam.test_tasks}
    assert m["collect"] == cfg and "lpdt" in m["code"] and m["created"]
    entry = m["datasets"][st.dataset_id(FAM, 45, "expert")]
    assert entry["n_episodes"] == 2 and entry["checkpoint_step"] == 40 and "mean_return" in entry
    assert entry["sha256"] == st.sha256_file(st.family_dir(tmp_path, FAM) / entry["path"])
    assert len(m["datasets"]) == 4
    st.verify_checksums(tmp_path, FAM)
    with open(st.family_dir(tmp_path, FAM) / entry["path"], "ab") as f:
        f.write(b"x")
    with pytest.raises(DataError, match="task-45-expert.*checksum mismatch"):
        st.verify_checksums(tmp_path, FAM)


def test_load_many_episodes(tmp_path: Path, fam) -> None:
    eps = make_episodes(0, 100)
    for t in range(3):
        st.write_task_dataset(tmp_path, fam, t, "expert", [st.Episode(e.observations, e.actions, e.rewards, t)
                                                              for e in eps], {})
    got = st.load_episodes(tmp_path, FAM, "expert", range(3))
    assert [len(v) for v in got.values()] == [100, 100, 100]


@pytest.mark.parametrize("layout", ["list", "flat", "stacked"])
def test_import_metadt_pickle(tmp_path: Path, fam, layout: str) -> None:
    eps = make_episodes(6, 3)
    if layout == "list":
        data = [{"observations": e.observations, "actions": e.actions, "rewards": e.rewards,
                 "next_observations": np.concatenate([e.observations[1:], e.last_observation[None]]),
                 "terminals": np.zeros(20)} for e in eps]
    elif layout == "flat":
        data = {"observations": np.concatenate([e.observations for e in eps]),
                "actions": np.concatenate([e.actions for e in eps]),
                "rewards": np.concatenate([e.rewards for e in eps])}
    else:
        data = {k: np.stack([getattr(e, k) for e in eps]) for k in ("observations", "actions", "rewards")}
    src = tmp_path / "task6.pkl"
    src.write_bytes(pickle.dumps(data))
    np.save(tmp_path / "task_goals.npy", point_robot_goals())  # Meta-DT's task file beside the pickle
    with pytest.warns(UserWarning, match="pickle.*only import files you trust"):
        import_metadt_pickle(src, tmp_path / "data", fam, 6, "expert")
    got = st.load_episodes(tmp_path / "data", FAM, "expert", [6])[6]
    assert len(got) == 3
    for x, y in zip(eps, got, strict=True):
        np.testing.assert_array_equal(x.observations, y.observations)
        np.testing.assert_array_equal(x.actions, y.actions)
        np.testing.assert_array_equal(x.rewards, y.rewards)
    if layout == "list":
        np.testing.assert_array_equal(got[0].last_observation, eps[0].last_observation)
    assert st.dataset_info(tmp_path / "data", FAM, 6, "expert")["source"] == "metadt_pickle"


def test_metadata_without_data_file_is_a_clear_error(tmp_path):
    """A dataset folder whose HDF5 file is gone (e.g. copied without it) is corrupt, not finished."""
    from lpdt.data.layout import DATA_FILE
    from lpdt.data.storage import dataset_info, dataset_path, write_task_dataset
    from lpdt.errors import DataError
    from tests.conftest import make_episodes

    eps = make_episodes([3], n_eps=2, T=20, obs_dim=2, act_dim=2)[3]
    write_task_dataset(tmp_path, "point_robot", 3, "expert", eps)
    assert dataset_info(tmp_path, "point_robot", 3, "expert") is not None
    (dataset_path(tmp_path, "point_robot", 3, "expert") / "data" / DATA_FILE).unlink()
    with pytest.raises(DataError, match=r"main_data.hdf5 is missing\); delete the folder"):
        dataset_info(tmp_path, "point_robot", 3, "expert")


def test_the_record_keeps_the_best_return_and_dataset_max_reads_it(tmp_path: Path, fam) -> None:
    """``max_return`` (Meta-DT's evaluation target) is written with the dataset; ``eval.target=dataset_max``
    takes it from the record, and from the episodes for a dataset written before the field existed."""
    from lpdt.eval.evaluate import dataset_max_returns

    for task, seed in ((3, 0), (4, 1)):
        st.write_task_dataset(tmp_path, fam, task, "expert", make_episodes(task, 6, seed=seed))
    best = {t: max(float(e.rewards.sum()) for e in st.load_episodes(tmp_path, FAM, "expert", [t])[t]) for t in (3, 4)}
    assert st.dataset_info(tmp_path, FAM, 3, "expert")["max_return"] == pytest.approx(best[3])
    assert dataset_max_returns(str(tmp_path), fam, "expert", [3, 4]) == pytest.approx(best)
    meta = st.dataset_path(tmp_path, FAM, 4, "expert") / "data" / "metadata.json"  # an older record
    data = json.loads(meta.read_text())
    del data["lpdt"]["max_return"]
    meta.write_text(json.dumps(data))
    assert "max_return" not in st.dataset_info(tmp_path, FAM, 4, "expert")
    assert dataset_max_returns(str(tmp_path), fam, "expert", [4]) == {4: pytest.approx(best[4])}


def test_episodes_digest_tells_data_apart_float_for_float():
    """The digest a run records of its data: equal for equal episodes (a copy, another key order), different
    when one reward moves by one float32 ulp, an episode is dropped, its end flag or final observation differs."""
    base = {t: make_episodes(t, 3, seed=t) for t in (0, 1)}

    def copy(eps):
        return {t: [st.Episode(e.observations.copy(), e.actions.copy(), e.rewards.copy(), e.task_id,
                               last_observation=None if e.last_observation is None else e.last_observation.copy(),
                               terminated=e.terminated) for e in es] for t, es in eps.items()}

    d = st.episodes_digest(base)
    assert len(d) == 64 and st.episodes_digest(copy(base)) == d
    assert st.episodes_digest({1: base[1], 0: base[0]}) == d  # task order of the mapping
    moved = copy(base)
    moved[1][2].rewards[5] = np.nextafter(moved[1][2].rewards[5], np.float32(np.inf))
    dropped = {0: base[0], 1: base[1][:2]}
    ended = copy(base)
    ended[0][0].terminated = not ended[0][0].terminated
    last = copy(base)
    last[0][1].last_observation = np.zeros(2, np.float32)
    swapped = {0: base[1], 1: base[0]}  # the same episodes under other task ids
    others = [st.episodes_digest(x) for x in (moved, dropped, ended, last, swapped)]
    assert d not in others and len(set(others)) == len(others)
    # the training data and the prompt sets are hashed as two sets: moving an episode between them shows
    assert st.episodes_digest(base, {0: []}) != st.episodes_digest({0: [], 1: base[1]}, {0: base[0]})
    # float64 arrays of the same values hash as the float32 the sampler reads
    as64 = copy(base)
    for e in (e for es in as64.values() for e in es):
        e.observations = e.observations.astype(np.float64)
    assert st.episodes_digest(as64) == d


def test_the_recollect_hint_repeats_the_collections_own_settings(tmp_path: Path, fam) -> None:
    """The command quoted by data errors is the one that makes these data again: the manifest's collect settings
    away from their defaults (brackets quoted for the shell), not how the work ran (workers, executor)."""
    assert st.collect_command(FAM, tmp_path) == f"lpdt collect family={FAM} data_dir={tmp_path}"  # no manifest
    for t in (0, 45):
        st.write_task_dataset(tmp_path, fam, t, "expert", make_episodes(t, 2), {})
    cfg = to_dict(CollectConfig(sac_steps=100, tasks=(0, 45), qualities=("expert",), workers=8, executor="serial",
                                rollout_noise=0.25))
    st.write_manifest(tmp_path, fam, cfg)
    cmd = st.collect_command(FAM, tmp_path)
    assert cmd == (f"lpdt collect family={FAM} data_dir={tmp_path} 'collect.qualities=[expert]' "
                   "collect.rollout_noise=0.25 collect.sac_steps=100 'collect.tasks=[0,45]'")
    # it parses back to those settings
    from lpdt.config import make_config

    words = [w.strip("'") for w in cmd.split()[2:]]
    got = make_config(overrides=words).collect
    assert (got.sac_steps, got.tasks, got.qualities, got.rollout_noise) == (100, (0, 45), ("expert",), 0.25)


def test_a_manifest_over_several_corrupt_datasets_names_them_all(tmp_path: Path, fam) -> None:
    paths = [st.write_task_dataset(tmp_path, fam, t, "expert", make_episodes(t, 2), {}) for t in (0, 1, 45)]
    for p in paths[:2]:
        with open(p / "data" / st.DATA_FILE, "ab") as f:
            f.write(b"x")
    with pytest.raises(DataError) as e:  # the collection's closing manifest: every bad dataset, not the first
        st.write_manifest(tmp_path, fam, to_dict(CollectConfig()))
    msg = str(e.value)
    assert msg.startswith(f"2 datasets of family '{FAM}' are corrupt") and "task-00-expert" in msg
    assert "task-01-expert" in msg and "task-45" not in msg and f"lpdt collect family={FAM}" in msg
