"""collect(): tiny budgets end to end, resume, stale settings, executors, checkpoint choice."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from lpdt.collect.jobs import checkpoint_path, choose_checkpoints, mixed_order
from lpdt.collect.pipeline import collect
from lpdt.config import make_config
from lpdt.data import storage as st
from lpdt.errors import ConfigError, DataError, MissingDependency

FAM = "point_robot"
TINY = ["collect.sac_steps=60", "collect.checkpoint_every=20", "collect.episodes=4", "collect.prompt_episodes=2",
        "collect.learning_starts=20", "collect.batch_size=16", "collect.hidden=16",
        "collect.checkpoint_eval_episodes=1"]


def tiny(tmp_path: Path, *extra: str):
    return make_config(overrides=[f"data_dir={tmp_path}", "collect.tasks=[0,1,46]", "collect.executor=serial",
                                  *TINY, *extra])


def test_choose_checkpoints() -> None:
    steps = [10, 20, 30, 40]
    assert choose_checkpoints(steps, [-20, -15, -8, -5], 0.5) == (30, 40)  # threshold -12.5
    assert choose_checkpoints(steps, [-20, -12.5, -8, -5], 0.5) == (20, 40)  # reaching it exactly counts
    assert choose_checkpoints(steps, [-20, -5, -10, -5], 0.5) == (20, 20)  # earliest best; medium <= expert
    assert choose_checkpoints(steps, [-7, -7, -7, -7], 0.5) == (10, 10)  # nothing learned
    assert choose_checkpoints(steps, [-20, -15, -8, -5], 0.0) == (10, 40)
    assert choose_checkpoints(steps, [-20, -15, -8, -5], 1.0) == (40, 40)
    with pytest.raises(ValueError):
        choose_checkpoints(steps, [1.0], 0.5)


def test_mixed_order_keeps_the_share_in_every_prefix() -> None:
    order = mixed_order(100, 0.3)
    assert order.sum() == 30
    assert order[:10].sum() == 3 and order[:50].sum() == 15
    assert mixed_order(4, 0.3).sum() == 1 and mixed_order(5, 0.0).sum() == 0 and mixed_order(5, 1.0).all()


def test_tiny_collection_writes_everything_and_resumes(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    cfg = tiny(tmp_path, "collect.qualities=[medium,expert,mixed,replay]")
    fdir = collect(cfg, progress=False)
    out = capsys.readouterr().out
    assert "60 SAC steps per task" in out and "FEWER than the paper's 2000" in out
    assert fdir == st.family_dir(tmp_path, FAM)
    for t in (0, 1, 46):
        for q in ("medium", "expert", "mixed", "replay"):
            eps = st.load_episodes(tmp_path, FAM, q, [t])[t]
            assert len(eps) == (3 if q == "replay" else 4)  # replay: all 60 / 20 training episodes
            assert all(len(e) == 20 for e in eps)
        assert len(st.load_prompts(tmp_path, FAM, [t])[t]) == 2
        info = st.dataset_info(tmp_path, FAM, t, "expert")
        assert info["checkpoint_step"] == info["expert_step"] in (20, 40, 60)
        assert set(info["checkpoint_scores"]) == {"20", "40", "60"}
        assert st.dataset_info(tmp_path, FAM, t, "mixed")["checkpoint_step"] == [info["medium_step"],
                                                                                 info["expert_step"]]
        assert checkpoint_path(tmp_path, FAM, t).is_file()
    prompt, expert = st.load_prompts(tmp_path, FAM, [0])[0], st.load_episodes(tmp_path, FAM, "expert", [0])[0]
    assert not np.array_equal(prompt[0].actions, expert[0].actions)  # separate rollout seed
    replay = st.load_episodes(tmp_path, FAM, "replay", [1])[1]
    assert replay[-1].seed is None and replay[0].observations[0].tolist() == [0.0, 0.0]
    m = st.read_manifest(tmp_path, FAM)
    assert len(m["datasets"]) == 15 and m["collect"]["episodes"] == 4 and m["sac_steps"] == 60
    st.verify_checksums(tmp_path, FAM)
    mtimes = {p: p.stat().st_mtime_ns for p in fdir.rglob("*.hdf5")}

    collect(cfg, progress=False)  # resume: nothing left to do
    out = capsys.readouterr().out
    assert "skipping 3 finished task(s) 0-1, 46" in out
    assert mtimes == {p: p.stat().st_mtime_ns for p in fdir.rglob("*.hdf5")}


def test_resume_rolls_out_missing_datasets_without_retraining(tmp_path: Path) -> None:
    import shutil

    cfg = tiny(tmp_path, "collect.tasks=[2,3]")
    collect(cfg, progress=False)
    ck = checkpoint_path(tmp_path, FAM, 3)
    ck_mtime = ck.stat().st_mtime_ns
    before = st.load_episodes(tmp_path, FAM, "medium", [3])[3]
    shutil.rmtree(st.dataset_path(tmp_path, FAM, 3, "medium"))
    collect(cfg, progress=False)
    assert ck.stat().st_mtime_ns == ck_mtime  # the SAC checkpoints were reused
    after = st.load_episodes(tmp_path, FAM, "medium", [3])[3]
    for a, b in zip(before, after, strict=True):  # same checkpoint, same seeds -> same episodes
        np.testing.assert_array_equal(a.actions, b.actions)


@pytest.mark.parametrize("backend", ["ensemble", "sb3"])
def test_a_collection_stopped_during_sac_finishes_when_run_again(tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                                 backend: str) -> None:
    """Ctrl-C in the SAC stage, when task 2's checkpoints are on disk but no dataset is: the second run
    keeps task 2's checkpoint file (not retrained), trains only tasks 3 and 9, and writes every dataset;
    task 2's data equal those of a collection that was never stopped."""
    import lpdt.collect.jobs as jobs

    cfg = tiny(tmp_path / "stopped", "collect.tasks=[2,3,9]", f"collect.backend={backend}")
    with monkeypatch.context() as m:
        if backend == "ensemble":  # one job trains the three tasks together, then saves their files in turn
            real_save, saved = jobs.save_task_checkpoints, []

            def save_then_stop(path, task, *a, **k):
                if saved:
                    raise KeyboardInterrupt
                saved.append(task)
                return real_save(path, task, *a, **k)

            m.setattr(jobs, "save_task_checkpoints", save_then_stop)
        else:  # one job per task: stop task 2's job after its SAC, before its rollouts

            def stop(*a, **k):
                raise KeyboardInterrupt

            m.setattr(jobs, "score_checkpoints", stop)
        with pytest.raises(KeyboardInterrupt):
            collect(cfg, progress=False)
    data = tmp_path / "stopped"
    ck = {t: checkpoint_path(data, FAM, t) for t in (2, 3, 9)}
    assert ck[2].is_file() and not ck[3].exists() and not ck[9].exists()
    assert all(st.dataset_info(data, FAM, t, q) is None for t in (2, 3, 9) for q in ("medium", "expert", st.PROMPT))
    ck2 = ck[2].stat().st_mtime_ns

    trained: list[list[int]] = []
    real_train = jobs._train
    monkeypatch.setattr(jobs, "_train", lambda c, fam, tasks, *a: (trained.append(list(tasks)),
                                                                  real_train(c, fam, tasks, *a))[1])
    collect(cfg, progress=False)
    assert sorted(t for ts in trained for t in ts) == [3, 9]  # task 2 was only rolled out
    assert ck[2].stat().st_mtime_ns == ck2
    assert len(st.read_manifest(data, FAM)["datasets"]) == 3 * 4  # medium, expert, mixed, prompt of each task
    st.verify_checksums(data, FAM)

    collect(tiny(tmp_path / "whole", "collect.tasks=[2,3,9]", f"collect.backend={backend}"), progress=False)
    for q in ("medium", "expert"):
        a = st.load_episodes(data, FAM, q, [2])[2]
        b = st.load_episodes(tmp_path / "whole", FAM, q, [2])[2]
        assert len(a) == len(b) == 4
        for x, y in zip(a, b, strict=True):
            np.testing.assert_array_equal(x.actions, y.actions)


def test_rollout_noise_rerolls_the_data_but_reuses_the_sac_checkpoints(tmp_path: Path) -> None:
    import shutil

    from lpdt.collect.jobs import fingerprint
    from lpdt.config import to_dict

    cfg = tiny(tmp_path, "collect.tasks=[4]", "collect.qualities=[expert]")
    collect(cfg, progress=False)
    # rollout_noise at its default (1.0) is left out of the fingerprint: data written before the key existed stay valid
    assert "rollout_noise" not in st.dataset_info(tmp_path, FAM, 4, "expert")["fingerprint"]
    assert "rollout_noise" not in fingerprint(to_dict(cfg.collect), 60)
    before = st.load_episodes(tmp_path, FAM, "expert", [4])[4]
    ck = checkpoint_path(tmp_path, FAM, 4)
    ck_mtime = ck.stat().st_mtime_ns
    cool = tiny(tmp_path, "collect.tasks=[4]", "collect.qualities=[expert]", "collect.rollout_noise=0.5")
    with pytest.raises(DataError, match="other settings.*rollout_noise: None -> 0.5"):
        collect(cool, progress=False)  # the data on disk were sampled at full noise
    for q in ("expert", st.PROMPT):
        shutil.rmtree(st.dataset_path(tmp_path, FAM, 4, q))
    collect(cool, progress=False)
    assert ck.stat().st_mtime_ns == ck_mtime  # only the rollouts changed: SAC was not retrained
    info = st.dataset_info(tmp_path, FAM, 4, "expert")
    assert info["fingerprint"]["rollout_noise"] == 0.5 and info["rollout_noise"] == 0.5
    after = st.load_episodes(tmp_path, FAM, "expert", [4])[4]
    assert not np.array_equal(before[0].actions, after[0].actions)
    with pytest.raises(ConfigError, match="rollout_noise"):
        tiny(tmp_path, "collect.rollout_noise=-1")


def test_other_settings_are_an_error_not_a_mix(tmp_path: Path) -> None:
    collect(tiny(tmp_path, "collect.tasks=[5]"), progress=False)
    with pytest.raises(DataError, match="other settings.*episodes"):
        collect(tiny(tmp_path, "collect.tasks=[5]", "collect.episodes=5"), progress=False)


def test_sb3_backend_through_the_pipeline(tmp_path: Path) -> None:
    collect(tiny(tmp_path, "collect.tasks=[4]", "collect.backend=sb3"), progress=False)
    info = st.dataset_info(tmp_path, FAM, 4, "expert")
    assert info["backend"] == "sb3" and info["n_episodes"] == 4


def run_job_with_pid(*args, progress=None):
    """``run_job``, returning also the id of the process it ran in (module level: pool workers import it)."""
    import os

    from lpdt.collect.jobs import run_job

    return os.getpid(), run_job(*args, progress=progress)


def test_process_pool_executor(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """executor=process: one job per task, each run in a pool worker (not here), every dataset written."""
    import os

    import lpdt.collect.pipeline as pipeline
    from lpdt.collect.jobs import run_job

    pids: list[int] = []
    real = pipeline.run_jobs

    def spy(fn, jobs, *a, **k):
        assert fn is run_job
        out = real(run_job_with_pid, jobs, *a, **k)
        pids.extend(p for p, _ in out)
        return [r for _, r in out]

    monkeypatch.setattr(pipeline, "run_jobs", spy)
    cfg = make_config(overrides=[f"data_dir={tmp_path}", "collect.tasks=[7,8]", "collect.executor=process",
                                 "collect.workers=2", *TINY])
    collect(cfg, progress=True)
    assert len(st.read_manifest(tmp_path, FAM)["datasets"]) == 8
    assert len(pids) == 2 and os.getpid() not in pids, f"collection jobs ran in this process ({os.getpid()}): {pids}"


def test_bad_settings_are_config_errors(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="qualities"):
        collect(tiny(tmp_path, "collect.qualities=[expert,great]"), progress=False)
    with pytest.raises(ConfigError, match="collect.tasks"):
        collect(tiny(tmp_path, "collect.tasks=[99]"), progress=False)
    with pytest.raises(ConfigError, match="unknown task family"):
        collect(make_config(overrides=["family=nope", f"data_dir={tmp_path}"]), progress=False)


def test_ray_missing_gives_the_install_hint(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """executor=ray without Ray: one error naming the install command (Ray is hidden where it is installed)."""
    import sys

    monkeypatch.setitem(sys.modules, "ray", None)  # `import ray` now raises ImportError
    with pytest.raises(MissingDependency, match=r"pip install 'lpdt\[ray\]'"):
        collect(tiny(tmp_path, "collect.executor=ray"), progress=False)
    assert not list(tmp_path.rglob("*.hdf5"))  # refused before any work


def test_medium_and_expert_from_one_checkpoint_is_warned(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """A budget of one SAC checkpoint gives every task's medium and expert data from that one policy: said."""
    collect(tiny(tmp_path, "collect.tasks=[5]", "collect.sac_steps=20", "collect.checkpoint_every=20",
                 "collect.qualities=[medium,expert]"), progress=False)
    err = capsys.readouterr().err
    assert "warning: the medium and expert data of 1 task(s) (5) come from the same SAC checkpoint" in err
    assert "collect.sac_steps=20 saves 1 checkpoint(s)" in err
    collect(tiny(tmp_path / "b", "collect.tasks=[5]", "collect.qualities=[expert]",
                 "collect.sac_steps=20", "collect.checkpoint_every=20"), progress=False)
    assert "warning" not in capsys.readouterr().err  # no medium data: nothing to warn about


def test_two_collections_of_one_folder_take_turns(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """Two collections of the same family folder at once (two sweeps side by side): the second waits on the
    folder's lock while the first trains, then resumes from what the first wrote -- it trains nothing and
    writes nothing twice. Without the lock both would train every task into the same files."""
    import threading

    import lpdt.collect.jobs as jobs
    import lpdt.collect.pipeline as pipeline

    said: list[str] = []
    real_print = print
    monkeypatch.setattr(pipeline, "print", lambda *a, **k: (said.append(" ".join(map(str, a))),
                                                             real_print(*a, **k))[1], raising=False)
    waiting = lambda: any("another collection is writing" in s for s in said)  # noqa: E731
    trained: list[int] = []
    started = threading.Event()
    real_train = jobs._train

    def train_once_the_other_waits(c, fam, tasks, *a):
        trained.extend(int(t) for t in tasks)
        started.set()
        for _ in range(200):  # hold the lock until the second collection is seen waiting on it (<= 10 s)
            if waiting():
                break
            time.sleep(0.05)
        return real_train(c, fam, tasks, *a)

    monkeypatch.setattr(jobs, "_train", train_once_the_other_waits)
    cfg = tiny(tmp_path)
    errors: list[BaseException] = []

    def first() -> None:
        try:
            collect(cfg, progress=False)
        except BaseException as e:  # noqa: BLE001 - re-raised in the test's thread below
            errors.append(e)

    a = threading.Thread(target=first)
    a.start()
    assert started.wait(60)
    collect(cfg, progress=False)  # the second: blocks on the lock until the first is done
    a.join(60)
    assert not errors and not a.is_alive()
    assert sorted(trained) == [0, 1, 46]  # each task trained once, by the first collection
    assert waiting()
    assert any("skipping 3 finished task(s) 0-1, 46" in s for s in said)
    st.verify_checksums(tmp_path, FAM)
    assert (st.family_dir(tmp_path, FAM) / pipeline.LOCK_FILE).read_text().startswith("pid ")


def test_replay_all_keeps_every_training_episode_in_a_seeded_order_and_is_its_own_collection(tmp_path: Path) -> None:
    """collect.replay=all: every one of the SAC agent's training episodes (200 steps / 20 = 10 here, not the
    last collect.episodes=4), stored in the task's seeded permutation so that a ratio prefix spans training;
    collect.replay=last keeps the last 4 in training order; the two are different data settings."""
    from lpdt.collect.jobs import replay_order, task_seed
    from lpdt.collect.policy import load_task_checkpoints

    base = [f"data_dir={tmp_path / 'all'}", "collect.tasks=[0,46]", "collect.executor=serial", *TINY,
            "collect.sac_steps=200", "collect.qualities=[expert,replay]"]
    cfg = make_config(overrides=[*base, "collect.replay=all"])
    collect(cfg, progress=False)
    for t in (0, 46):
        kept = load_task_checkpoints(checkpoint_path(tmp_path / "all", FAM, t)).episodes
        assert len(kept) == 10  # every training episode, the random warm-up's first
        eps = st.load_episodes(tmp_path / "all", FAM, "replay", [t])[t]
        order = replay_order(10, task_seed(0, t, "replay"))
        assert sorted(order.tolist()) == list(range(10)) and order.tolist() != list(range(10))
        for e, i in zip(eps, order, strict=True):
            np.testing.assert_array_equal(e.actions, kept[int(i)].actions)
            np.testing.assert_array_equal(e.rewards, kept[int(i)].rewards)
        half = st.load_episodes(tmp_path / "all", FAM, "replay", [t], ratio=0.5)[t]
        assert [h.actions.tobytes() for h in half] == [e.actions.tobytes() for e in eps[:5]]  # a nested prefix
        info = st.dataset_info(tmp_path / "all", FAM, t, "replay")
        assert info["replay"] == "all" and info["order"] == "seeded permutation"
    last = make_config(overrides=[f"data_dir={tmp_path / 'last'}", *base[1:]])
    collect(last, progress=False)
    kept = load_task_checkpoints(checkpoint_path(tmp_path / "last", FAM, 0)).episodes
    eps = st.load_episodes(tmp_path / "last", FAM, "replay", [0])[0]
    assert len(kept) == 4 and [e.actions.tobytes() for e in eps] == [k.actions.tobytes() for k in kept]
    assert st.dataset_info(tmp_path / "last", FAM, 0, "replay")["order"] == "training"
    assert "replay" not in st.dataset_info(tmp_path / "last", FAM, 0, "expert")["fingerprint"]  # older data match
    with pytest.raises((ConfigError, DataError), match="replay"):
        collect(make_config(overrides=[f"data_dir={tmp_path / 'last'}", *base[1:], "collect.replay=all"]),
                progress=False)
