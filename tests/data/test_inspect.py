"""``data info`` summaries and ``data verify`` on small hand-made point_robot datasets with known numbers."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from lpdt.config import CollectConfig, to_dict
from lpdt.data import inspect as di
from lpdt.data import storage as st
from lpdt.envs import get_family

FAM = "point_robot"


def ep(task: int, ret: float, T: int = 20, seed: int = 0) -> st.Episode:
    """A point_robot episode of length T whose rewards sum to ``ret``."""
    rng = np.random.default_rng(seed)
    return st.Episode(rng.normal(size=(T, 2)).astype(np.float32), rng.uniform(-0.1, 0.1, (T, 2)).astype(np.float32),
                      np.full(T, ret / T, np.float32), task)


def make_data(root: Path) -> Path:
    """Task 3 (train) and 47 (test): expert returns (-4, -2, -6) / (-1, -3); task 3 medium (-9, -7) and one prompt."""
    fam = get_family(FAM)
    ck = {"checkpoint_scores": {"20": -8.0, "40": -3.5}, "medium_step": 20, "expert_step": 40}
    st.write_task_dataset(root, fam, 3, "expert", [ep(3, r, seed=i) for i, r in enumerate((-4, -2, -6))],
                          {**ck, "checkpoint_step": 40, "checkpoint_score": -3.5})
    st.write_task_dataset(root, fam, 47, "expert", [ep(47, r, T=10, seed=i) for i, r in enumerate((-1, -3))],
                          {"checkpoint_step": 60, "checkpoint_score": -1.25})
    st.write_task_dataset(root, fam, 3, "medium", [ep(3, r, seed=5 + i) for i, r in enumerate((-9, -7))],
                          {**ck, "checkpoint_step": 20, "checkpoint_score": -8.0})
    st.write_task_dataset(root, fam, 3, "prompt", [ep(3, -2.5, seed=9)])
    st.write_manifest(root, fam, to_dict(CollectConfig()), extra={"sac_steps": 60})
    return root


def test_summary_has_hand_checked_numbers(tmp_path: Path) -> None:
    from lpdt.data.references import reference_returns

    root = make_data(tmp_path)
    reference_returns(root, get_family(FAM), [3, 47])
    s = di.family_summary(root, FAM)
    ex = s["qualities"]["expert"]
    assert ex["tasks"] == [3, 47] and ex["episodes"] == 5 and ex["steps"] == 3 * 20 + 2 * 10
    t3, t47 = ex["per_task"]["3"], ex["per_task"]["47"]
    assert (t3["split"], t47["split"]) == ("train", "test")
    assert t3["return_mean"] == pytest.approx(-4.0) and t3["return_min"] == pytest.approx(-6.0)
    assert t3["return_max"] == pytest.approx(-2.0) and t47["return_mean"] == pytest.approx(-2.0)
    assert t3["ratio_episodes"] == {"1.0": 3, "0.5": 2, "0.1": 1, "0.05": 1, "0.01": 1}
    assert s["qualities"]["medium"]["per_task"]["3"]["return_mean"] == pytest.approx(-8.0)
    assert list(s["qualities"]) == ["medium", "expert", "prompt"]
    assert s["checkpoints"]["3"] == {"medium_step": 20, "medium_score": -8.0, "expert_step": 40,
                                     "expert_score": -3.5, "all_scores": {"20": -8.0, "40": -3.5}}
    assert s["checkpoints"]["47"] == {"expert_step": 60, "expert_score": -1.25}
    assert s["references"]["expert"] == {"3": pytest.approx(-4.0), "47": pytest.approx(-2.0)}
    assert s["provenance"]["sac_steps"] == 60 and s["provenance"]["collect"]["episodes"] == 100
    assert "git_commit" in s["provenance"]["code"] or "lpdt" in s["provenance"]["code"]
    json.dumps(s)  # plain JSON types
    text = di.format_summary(s)
    assert "expert: 2 tasks, 5 episodes, 80 steps" in text
    assert "ratio subsets (episodes per task): 1.0: 2-3, 0.5: 1-2, 0.1: 1" in text
    row = next(ln for ln in text.splitlines() if ln.split()[:2] == ["3", "train"] and "-4.00" in ln)
    assert row.split()[2:7] == ["3", "60", "-4.00", "-6.00", "-2.00"]
    assert row.rstrip().endswith(f"{s['references']['random']['3']:.2f} / -4.00")
    assert "task   3  medium 20: -8.00   expert 40: -3.50" in text
    assert di.find_families(root) == [FAM]


def test_verify_reports_each_problem_on_one_line_and_changes_nothing(tmp_path: Path) -> None:
    import h5py

    root = make_data(tmp_path)
    assert di.verify_family(root, FAM) == (4, [])
    fdir = st.family_dir(root, FAM)
    files = {q: st.dataset_path(root, FAM, 3, q) / "data" / st.DATA_FILE for q in ("expert", "medium", "prompt")}
    data = bytearray(files["expert"].read_bytes())
    data[len(data) // 2] ^= 0xFF
    files["expert"].write_bytes(bytes(data))  # corrupt: checksum mismatch
    files["medium"].unlink()  # missing
    # mis-shaped but consistent checksums: an episode removed from the prompt file, both records re-hashed
    with h5py.File(files["prompt"], "a") as f:
        f.create_group("episode_1")
        f["episode_1"].create_dataset("observations", data=np.zeros((21, 3), np.float32))
        f["episode_1"].create_dataset("actions", data=np.zeros((20, 2), np.float32))
        f["episode_1"].create_dataset("rewards", data=np.zeros(20, np.float32))
    sha = st.sha256_file(files["prompt"])
    meta = files["prompt"].parent / st.META_FILE
    rec = json.loads(meta.read_text())
    rec["lpdt"]["sha256"] = sha
    meta.write_text(json.dumps(rec))
    m = json.loads((fdir / st.MANIFEST_FILE).read_text())
    m["datasets"][st.dataset_id(FAM, 3, "prompt")]["sha256"] = sha
    (fdir / st.MANIFEST_FILE).write_text(json.dumps(m))
    before = {p: p.read_bytes() for p in fdir.rglob("*") if p.is_file()}
    n, problems = di.verify_family(root, FAM)
    assert n == 4 and len(problems) == 5  # task 47's expert data is fine
    by_id = {p.split(": ")[1]: p for p in problems}
    assert "checksum mismatch" in by_id[st.dataset_id(FAM, 3, "expert")]
    assert "missing" in by_id[st.dataset_id(FAM, 3, "medium")]
    prompt = [p for p in problems if st.dataset_id(FAM, 3, "prompt") in p]
    assert any("2 episodes, the manifest says 1" in p for p in prompt)
    assert any("episode_1 has observations (21, 3)" in p and "[T+1, 2]" in p for p in prompt)
    assert any("40 steps, the manifest says 20" in p for p in prompt) and len(prompt) == 3
    assert all("\n" not in p and "re-make it: `lpdt collect family=point_robot" in p for p in problems)
    assert before == {p: p.read_bytes() for p in fdir.rglob("*") if p.is_file()}  # nothing modified


def test_verify_lists_datasets_missing_from_the_manifest_and_a_missing_manifest(tmp_path: Path) -> None:
    root = make_data(tmp_path)
    st.write_task_dataset(root, FAM, 5, "expert", [ep(5, -1.0)])  # written after the manifest
    n, problems = di.verify_family(root, FAM)
    assert n == 4 and len(problems) == 1 and "task-05-expert-v0: on disk but not in the manifest" in problems[0]
    (st.family_dir(root, FAM) / st.MANIFEST_FILE).unlink()
    n, problems = di.verify_family(root, FAM)
    assert n == 0 and len(problems) == 1 and "no manifest" in problems[0]
    assert di.family_dirs_without_manifest(root) == [FAM]


def test_cheetah_vel_info_shows_the_velocity_error_of_each_dataset(tmp_path: Path) -> None:
    fam = get_family("cheetah_vel")
    target = fam.task_params(46)["velocity"]
    T, dt = 10, 0.05
    eps = []
    for speed in (target + 0.1, target - 0.3):  # torso x moving at a constant speed: |v - v*| = 0.1 and 0.3
        obs = np.zeros((T, 20), np.float32)
        obs[:, 17] = speed * dt * np.arange(T)
        eps.append(st.Episode(obs, np.zeros((T, 6), np.float32), np.full(T, -1.0, np.float32), 46,
                              last_observation=np.r_[np.zeros(17), speed * dt * T, 0, 0].astype(np.float32)))
    st.write_task_dataset(tmp_path, fam, 46, "expert", eps, {"checkpoint_step": 10, "checkpoint_score": -1.0})
    st.write_manifest(tmp_path, fam, to_dict(CollectConfig()), extra={"sac_steps": 10})
    s = di.family_summary(tmp_path, "cheetah_vel")
    assert s["qualities"]["expert"]["per_task"]["46"]["velocity_error"] == pytest.approx(0.2, abs=1e-4)
    row = next(ln for ln in di.format_summary(s).splitlines() if ln.split()[:2] == ["46", "test"])
    assert row.split()[7] == "0.200"
    point = di.family_summary(make_data(tmp_path / "pr"), FAM)
    assert "velocity_error" not in point["qualities"]["expert"]["per_task"]["3"]


def test_ant_dir_info_shows_each_tasks_velocity_along_its_goal(tmp_path: Path) -> None:
    """Rewards r = v·d - 0.5 |a|^2 + 1 with known v·d: data info's goal velocity is their episode mean, read
    without importing MuJoCo."""
    import subprocess
    import sys

    fam = get_family("ant_dir")
    T = 10
    eps = []
    for v in (0.5, 1.5):
        a = np.full((T, 8), 0.25, np.float32)  # 0.5 * |a|^2 = 0.5 * 8 * 0.0625 = 0.25
        eps.append(st.Episode(np.zeros((T, 27), np.float32), a, np.full(T, v - 0.25 + 1.0, np.float32), 47))
    st.write_task_dataset(tmp_path, fam, 47, "expert", eps)
    st.write_manifest(tmp_path, fam, to_dict(CollectConfig()), extra={"sac_steps": 10})
    s = di.family_summary(tmp_path, "ant_dir")
    assert s["qualities"]["expert"]["per_task"]["47"]["goal_velocity"] == pytest.approx(1.0, abs=1e-5)
    lines = di.format_summary(s).splitlines()
    assert "v_goal" in next(ln for ln in lines if ln.split()[:1] == ["task"])
    assert next(ln for ln in lines if ln.split()[:2] == ["47", "test"]).split()[7] == "1.000"
    code = ("import sys; from lpdt.data import inspect as di; "
            f"s = di.family_summary({str(tmp_path)!r}, 'ant_dir'); "
            "assert abs(s['qualities']['expert']['per_task']['47']['goal_velocity'] - 1.0) < 1e-5; "
            "assert 'mujoco' not in sys.modules, 'data info imported mujoco'")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_success_rate_is_stored_with_a_dataset_and_shown(tmp_path: Path) -> None:
    """Episodes that know whether they succeeded (Meta-World's info["success"]) give the dataset a success
    rate in its metadata, which data info shows; episodes that do not know give none."""
    fam = get_family(FAM)
    eps = [ep(47, -1.0, seed=i) for i in range(4)]
    for e, s in zip(eps, (True, False, True, True), strict=True):
        e.success = s
    st.write_task_dataset(tmp_path, fam, 47, "expert", eps)
    st.write_task_dataset(tmp_path, fam, 3, "expert", [ep(3, -2.0)])
    st.write_manifest(tmp_path, fam, to_dict(CollectConfig()), extra={"sac_steps": 10})
    assert st.dataset_info(tmp_path, FAM, 47, "expert")["success_rate"] == 0.75
    assert "success_rate" not in st.dataset_info(tmp_path, FAM, 3, "expert")
    mixed = [ep(7, -1.0, seed=i) for i in range(2)]
    mixed[0].success = True  # one episode knows, one does not: no rate (it would count the unknown as failed)
    st.write_task_dataset(tmp_path / "m", fam, 7, "expert", mixed)
    assert "success_rate" not in st.dataset_info(tmp_path / "m", FAM, 7, "expert")
    s = di.family_summary(tmp_path, FAM)
    assert s["qualities"]["expert"]["per_task"]["47"]["success_rate"] == 0.75
    row = next(ln for ln in di.format_summary(s).splitlines() if ln.split()[:2] == ["47", "test"])
    assert row.split()[7] == "0.75"
