"""``lpdt eval --video``: one GIF per test task of a real evaluation episode (lpdt/eval/video.py)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

import lpdt.eval.evaluate as evaluate
from lpdt.config import make_config
from lpdt.envs import get_family
from lpdt.envs.rollout import run_batched
from lpdt.eval.video import GL_HINT, EpisodeRecorder, task_tag
from tests.eval.test_evaluate import tiny_run  # noqa: F401 - the fixture
from tests.eval.test_rollout import ConstantPolicy

PIL = pytest.importorskip("PIL.Image")
ROOT = Path(__file__).resolve().parents[2]


def _gif(path: Path) -> list[np.ndarray]:
    im = PIL.open(path)
    frames = []
    for k in range(im.n_frames):
        im.seek(k)
        frames.append(np.asarray(im.convert("RGB")))
    return frames


def test_point_robot_videos_are_the_evaluated_episodes(tiny_run, tmp_path: Path) -> None:  # noqa: F811
    model, cfg, info = tiny_run
    ecfg = make_config(overrides=["eval.episodes=2", "eval.seeds=[4,5]"]).eval
    fam = get_family("point_robot")
    plain = evaluate.evaluate_model(model, cfg, info, ecfg)
    rec = EpisodeRecorder(fam, tmp_path / "vid")
    pols = []
    res = evaluate.evaluate_model(model, cfg, info, ecfg, recorder=rec, wrap_policy=lambda p: pols.append(p) or p)
    assert [s["per_task"] for s in res["seeds"]] == [s["per_task"] for s in plain["seeds"]]  # recording changes nothing
    written = rec.finish()
    assert sorted(p.name.split("_")[2] for p in written) == sorted(f"task{t}" for t in fam.test_tasks)
    # the first seed's first episode of each task (replayed with that seed's policy): its return is in the name
    ep0 = run_batched(fam, fam.test_tasks, 2, pols[0], seed=4)
    for k, t in enumerate(fam.test_tasks):
        (path,) = [p for p in written if f"_task{t}_" in p.name]
        assert float(re.search(r"_return(-?[0-9.]+)\.gif$", path.name).group(1)) == pytest.approx(
            ep0.returns[k, 0], abs=0.05)
        frames = _gif(path)
        assert len(frames) == fam.max_episode_steps + 1  # the start, then one frame per step
        assert frames[0].shape == (240, 320, 3)
        assert not np.array_equal(frames[1], frames[-1])  # the path grows


def test_a_rendering_failure_is_one_line_and_the_evaluation_runs_on(tmp_path: Path, monkeypatch) -> None:
    from lpdt.envs.point_robot import PointRobotEnv

    fam = get_family("point_robot")
    rec = EpisodeRecorder(fam, tmp_path / "vid")
    rec.drawn = False  # as if it were a rendered family whose GL backend is missing
    monkeypatch.setattr(rec, "env_kwargs", lambda: {})

    def broken(self):
        raise RuntimeError("gladLoadGL error\nmore")

    monkeypatch.setattr(PointRobotEnv, "render", broken)
    still = run_batched(fam, fam.test_tasks[:2], 2, ConstantPolicy([0.1, 0.0]), seed=0)
    res = run_batched(fam, fam.test_tasks[:2], 2, ConstantPolicy([0.1, 0.0]), seed=0, recorder=rec)
    np.testing.assert_array_equal(res.returns, still.returns)  # the rollout itself is unaffected
    assert rec.error is not None and GL_HINT in rec.error and "gladLoadGL error" in rec.error
    assert "\n" not in rec.error and rec.finish() == [] and not (tmp_path / "vid").exists()


def test_task_tags_name_the_parameter() -> None:
    assert task_tag(get_family("cheetah_dir"), 1) == "direction-1.00"
    assert re.fullmatch(r"goal-?[0-9.]+_-?[0-9.]+", task_tag(get_family("point_robot"), 0))


def test_mujoco_video_renders_the_agent_off_screen(tmp_path: Path) -> None:
    """HalfCheetah through EGL (or OSMesa) in a fresh process (the GL backend is chosen at mujoco's import)."""
    pytest.importorskip("mujoco")
    script = textwrap.dedent(f"""
        import numpy as np
        from lpdt.envs import get_family
        from lpdt.envs.rollout import run_batched
        from lpdt.eval.video import EpisodeRecorder
        from tests.eval.test_rollout import ConstantPolicy
        fam = get_family("cheetah_dir")
        rec = EpisodeRecorder(fam, {str(tmp_path)!r}, every=20)
        res = run_batched(fam, [1], 2, ConstantPolicy(np.zeros(6)), seed=0, recorder=rec)
        print("ERROR", rec.error) if rec.error else print("WROTE", *rec.finish(), "RET", res.returns[0, 0])
    """)
    for backend in ("egl", "osmesa"):
        env = {**os.environ, "MUJOCO_GL": backend, "PYOPENGL_PLATFORM": backend, "OMP_NUM_THREADS": "1",
               "PYTHONPATH": f"{ROOT / 'src'}{os.pathsep}{ROOT}"}
        out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, env=env, timeout=300,
                             cwd=ROOT)
        if "WROTE" in out.stdout:
            break
    else:
        pytest.skip(f"no GL backend renders here (egl, osmesa): {out.stdout.strip()[-300:]} {out.stderr[-300:]}")
    (path,) = [Path(p) for p in out.stdout.split("WROTE")[1].split("RET")[0].split()]
    assert path.name.startswith("cheetah_dir_task1_direction-1.00_return")
    frames = _gif(path)
    assert len(frames) == 1 + get_family("cheetah_dir").max_episode_steps // 20  # the start, then every 20th step
    f = frames[0].astype(float)
    assert f.shape == (240, 320, 3) and f.std() > 10  # a scene, not a blank frame
