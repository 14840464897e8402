"""npz export: the arrays, and the round trip collect tiny -> export -> re-import -> identical episodes."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lpdt.collect.pipeline import collect
from lpdt.config import make_config
from lpdt.data import storage as st
from lpdt.data.export import export_family, read_npz
from lpdt.data.importers import import_npz_dir
from lpdt.envs import get_family
from lpdt.errors import DataError

FAM = "point_robot"
TINY = ["collect.sac_steps=40", "collect.checkpoint_every=20", "collect.episodes=3", "collect.prompt_episodes=2",
        "collect.learning_starts=20", "collect.batch_size=16", "collect.hidden=16",
        "collect.checkpoint_eval_episodes=1", "collect.executor=serial", "collect.qualities=[medium,expert]"]


def same_episodes(a: list[st.Episode], b: list[st.Episode]) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        for k in ("observations", "actions", "rewards", "last_observation"):
            np.testing.assert_array_equal(getattr(x, k), getattr(y, k))
        assert (x.terminated, x.seed, x.task_id) == (y.terminated, y.seed, y.task_id)


def test_round_trip_collect_export_import(tmp_path: Path) -> None:
    data, out, back = tmp_path / "data", tmp_path / "export", tmp_path / "back"
    collect(make_config(overrides=[f"data_dir={data}", "collect.tasks=[1,48]", *TINY]), progress=False)
    folder = export_family(data, FAM, out)
    assert folder == out / FAM
    names = sorted(p.name for p in folder.iterdir())
    assert names == ["export.json", *sorted(f"task-{t:02d}-{q}.npz" for t in (1, 48)
                                            for q in ("expert", "medium", "prompt"))]
    fam = get_family(FAM)
    with np.load(folder / "task-48-expert.npz") as z:
        eps = st.load_episodes(data, FAM, "expert", [48])[48]
        assert z["observations"].shape == (60, 2) and z["actions"].shape == (60, 2) and z["rewards"].shape == (60,)
        assert z["episode_lengths"].tolist() == [20, 20, 20]
        assert z["timeouts"].nonzero()[0].tolist() == [19, 39, 59] and not z["terminals"].any()  # time limit
        np.testing.assert_array_equal(z["next_observations"][:19], z["observations"][1:20])
        np.testing.assert_array_equal(z["next_observations"][19], eps[0].last_observation)
        np.testing.assert_allclose(z["task_goal"], fam.task_params(48)["goal"])
        assert json.loads(str(z["task_params"])) == fam.task_params(48) and int(z["task_id"]) == 48
        assert z["seeds"].tolist() == [e.seed for e in eps]
    index = json.loads((folder / "export.json").read_text())
    assert len(index["files"]) == 6 and index["references"] == st.read_manifest(data, FAM)["references"]

    res = import_npz_dir(out, back, fam)
    assert len(res["datasets"]) == 6
    for q in ("medium", "expert", "prompt"):
        for t in (1, 48):
            same_episodes(st.load_episodes(data, FAM, q, [t])[t], st.load_episodes(back, fam, q, [t])[t])
    for q in ("medium", "expert"):  # the datasets' records (checkpoints, seeds, settings) travel in export.json
        old_rec, new_rec = st.dataset_info(data, FAM, 48, q), st.dataset_info(back, FAM, 48, q)
        for k in ("checkpoint_step", "checkpoint_score", "checkpoint_scores", "fingerprint", "rollout_seed"):
            assert new_rec[k] == old_rec[k]
        assert new_rec["source"] == "npz" and new_rec["source_file"] == f"task-48-{q}.npz"
    # the references are recomputed by the same protocol on the same tasks: the same numbers
    assert st.read_manifest(back, FAM)["references"]["expert"] == st.read_manifest(data, FAM)["references"]["expert"]
    assert st.read_manifest(back, FAM)["references"]["random"] == st.read_manifest(data, FAM)["references"]["random"]
    # exporting the re-imported data gives the same arrays
    again = export_family(back, FAM, tmp_path / "again", qualities=["expert"])
    assert sorted(p.name for p in again.glob("*.npz")) == ["task-01-expert.npz", "task-48-expert.npz"]
    with np.load(again / "task-01-expert.npz") as z1, np.load(folder / "task-01-expert.npz") as z0:
        for k in z0.files:
            np.testing.assert_array_equal(z1[k], z0[k])


def test_npz_of_other_tasks_or_broken_is_a_data_error(tmp_path: Path) -> None:
    fam = get_family(FAM)
    rng = np.random.default_rng(0)
    eps = [st.Episode(rng.normal(size=(5, 2)).astype(np.float32), rng.normal(size=(5, 2)).astype(np.float32),
                      rng.normal(size=5).astype(np.float32), 2)]
    st.write_task_dataset(tmp_path / "d", fam, 2, "expert", eps)
    st.write_manifest(tmp_path / "d", fam, {})
    folder = export_family(tmp_path / "d", FAM, tmp_path / "x")
    t, q, got = read_npz(folder / "task-02-expert.npz", fam)
    assert (t, q) == (2, "expert")
    same_episodes(got, st.load_episodes(tmp_path / "d", FAM, "expert", [2])[2])
    np.save(tmp_path / "goals.npy", rng.uniform(-1, 1, (50, 2)))
    other = get_family(FAM, tasks_file=tmp_path / "goals.npy")
    with pytest.raises(DataError, match=r"made for task 2 with parameters .*family_tasks="):
        import_npz_dir(tmp_path / "x", tmp_path / "e", other)
    (folder / "task-02-expert.npz").write_bytes(b"PK\x03\x04 broken")
    with pytest.raises(DataError, match=r"cannot read .*task-02-expert.npz"):
        import_npz_dir(tmp_path / "x", tmp_path / "e", fam)
    assert not (tmp_path / "e").exists()
    with pytest.raises(DataError, match="no exported files"):
        import_npz_dir(tmp_path / "nothing", tmp_path / "e", fam)
