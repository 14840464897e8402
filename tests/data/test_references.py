"""Normalised-score references: computed at collection, hand-checked, cached in the manifest, recomputed when stale."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lpdt.collect.pipeline import collect
from lpdt.config import CollectConfig, make_config, to_dict
from lpdt.data import references as refs
from lpdt.data import storage as st
from lpdt.envs import get_family
from lpdt.errors import DataError

FAM = "point_robot"
TASKS = [0, 46]
TINY = ["collect.sac_steps=40", "collect.checkpoint_every=20", "collect.episodes=3", "collect.prompt_episodes=1",
        "collect.learning_starts=20", "collect.batch_size=16", "collect.hidden=16",
        "collect.checkpoint_eval_episodes=1", "collect.executor=serial"]


@pytest.fixture(scope="module")
def collected(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A tiny point_robot collection of tasks 0 and 46 (medium + expert)."""
    data = tmp_path_factory.mktemp("refs")
    collect(make_config(overrides=[f"data_dir={data}", "collect.tasks=[0,46]", "collect.qualities=[medium,expert]",
                                   *TINY]), progress=False)
    return data


def test_collection_stores_hand_checkable_references(collected: Path) -> None:
    from lpdt.eval.evaluate import random_reference

    fam = get_family(FAM)
    ref = st.read_manifest(collected, FAM)["references"]
    assert ref["protocol"] == {"random_policy": "uniform", "random_episodes": 20, "random_seeds": [0, 1, 2],
                               "expert_quality": "expert"}
    assert set(ref["random"]) == set(ref["expert"]) == {"0", "46"}
    for t in TASKS:  # expert: the mean of the expert episodes' returns, read back from disk
        eps = st.load_episodes(collected, FAM, "expert", [t])[t]
        assert len(eps) == 3
        assert ref["expert"][str(t)] == pytest.approx(np.mean([float(e.rewards.sum()) for e in eps]), rel=1e-6)
        assert ref["expert_sha256"][str(t)] == st.dataset_info(collected, FAM, t, "expert")["sha256"]
    # random: the same protocol as eval's random_reference (its score is the mean over the tasks)
    want = random_reference(fam, refs.REFERENCE_EPISODES, refs.REFERENCE_SEEDS, TASKS)
    assert np.mean([ref["random"][str(t)] for t in TASKS]) == pytest.approx(want["mean"], rel=1e-9)
    assert ref["random"]["0"] != ref["random"]["46"]  # per task, not one number
    assert -20 * 1.5 < ref["random"]["0"] < 0  # point_robot: 20 steps of -distance, goals within [-1, 1]^2
    got = refs.reference_returns(collected, fam, TASKS)
    assert got == {"random": {k: ref["random"][k] for k in ("0", "46")},
                   "expert": {k: ref["expert"][k] for k in ("0", "46")}}


def test_references_are_cached_and_recomputed_only_when_stale(collected: Path, monkeypatch: pytest.MonkeyPatch
                                                             ) -> None:
    fam = get_family(FAM)
    calls: list[tuple[str, list[int]]] = []
    real_random, real_expert = refs.random_returns, refs.expert_returns

    def count_random(family: object, tasks: list[int]) -> dict[int, float]:
        calls.append(("random", list(tasks)))
        return real_random(family, tasks)

    def count_expert(data_dir: Path, family: object, tasks: list[int]) -> dict[int, float]:
        calls.append(("expert", list(tasks)))
        return real_expert(data_dir, family, tasks)

    monkeypatch.setattr(refs, "random_returns", count_random)
    monkeypatch.setattr(refs, "expert_returns", count_expert)
    first = refs.reference_returns(collected, fam, TASKS)
    st.write_manifest(collected, fam, to_dict(CollectConfig()))  # a rewrite (e.g. a resumed collect) keeps them
    assert refs.reference_returns(collected, fam, TASKS) == first
    assert calls == []
    # the expert data of task 46 changes (re-collected): only its references are recomputed, once
    eps = st.load_episodes(collected, FAM, "expert", [46])[46]
    for e in eps:
        e.rewards = e.rewards - 1.0
    st.write_task_dataset(collected, fam, 46, "expert", eps)
    st.write_manifest(collected, fam, to_dict(CollectConfig()))
    again = refs.reference_returns(collected, fam, TASKS)
    assert calls == [("expert", [46]), ("random", [46])]
    assert again["expert"]["46"] == pytest.approx(first["expert"]["46"] - 20.0, rel=1e-5)  # 20 steps, -1 each
    assert again["expert"]["0"] == first["expert"]["0"]
    refs.reference_returns(collected, fam, TASKS)
    assert len(calls) == 2
    # another protocol (e.g. more episodes) invalidates every cached number
    monkeypatch.setattr(refs, "REFERENCE_EPISODES", 2)
    refs.reference_returns(collected, fam, [0])
    assert calls[2:] == [("expert", [0]), ("random", [0])]
    assert st.read_manifest(collected, FAM)["references"]["protocol"]["random_episodes"] == 2


def test_a_task_without_expert_data_or_of_other_params_is_a_data_error(collected: Path, tmp_path: Path) -> None:
    with pytest.raises(DataError, match="no expert dataset for task 5 .*lpdt collect"):
        refs.reference_returns(collected, get_family(FAM), [0, 5])
    np.save(tmp_path / "goals.npy", np.random.default_rng(0).uniform(-1, 1, (50, 2)))
    with pytest.raises(DataError, match="other task parameters"):  # never the cached numbers of other tasks
        refs.reference_returns(collected, get_family(FAM, tasks_file=tmp_path / "goals.npy"), [0])


def test_no_references_without_expert_quality_or_when_switched_off(tmp_path: Path) -> None:
    collect(make_config(overrides=[f"data_dir={tmp_path}", "collect.tasks=[3]", "collect.qualities=[medium]",
                                   *TINY]), progress=False)
    assert "references" not in st.read_manifest(tmp_path, FAM)
    off = make_config(overrides=[f"data_dir={tmp_path}", "collect.tasks=[3]", "collect.references=false", *TINY])
    collect(off, progress=False)  # adds the expert data of task 3 (the switch is not a data setting)
    assert "references" not in st.read_manifest(tmp_path, FAM)
    refs.reference_returns(tmp_path, get_family(FAM), [3])  # computed when first asked for
    assert set(st.read_manifest(tmp_path, FAM)["references"]["expert"]) == {"3"}


def test_normalized_score_on_known_inputs() -> None:
    assert refs.normalized_score(-5.0, -10.0, 0.0) == pytest.approx(50.0)
    assert refs.normalized_score(-10.0, -10.0, 0.0) == 0.0
    assert refs.normalized_score(0.0, -10.0, 0.0) == pytest.approx(100.0)
    assert refs.normalized_score(30.0, 10.0, 20.0) == pytest.approx(200.0)  # beyond the expert
    assert refs.normalized_score(0.0, 10.0, 20.0) == pytest.approx(-100.0)  # below random
    with pytest.raises(DataError, match="expert reference equals the random reference"):
        refs.normalized_score(1.0, 3.0, 3.0)
    with pytest.raises(DataError, match="finite"):
        refs.normalized_score(float("nan"), 0.0, 1.0)
