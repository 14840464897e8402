"""evaluate_model's policy wrapper, benchmarks/dt_tracking.py's velocity from recorded observations and
benchmarks/ant_control.py's split of an Ant-dir return."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

import lpdt.eval.evaluate as evaluate
import lpdt.train.loop as loop
from lpdt.config import make_config
from lpdt.envs import get_family
from lpdt.envs.rollout import run_batched
from lpdt.runs import load_run
from tests.eval.test_rollout import ConstantPolicy

TINY = ["train.steps=2", "train.batch_per_task=1", "train.warmup_steps=1", "train.log_every=1",
        "train.ckpt_every=2", "model.backbone.n_layer=1", "model.backbone.hidden=24", "model.backbone.n_head=3",
        "model.context_len=4", "model.prompt_len=2", "device=cpu"]
ROOT = Path(__file__).resolve().parents[2]


def _tracking():
    spec = importlib.util.spec_from_file_location("dt_tracking", ROOT / "benchmarks" / "dt_tracking.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _ant_control(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))  # it imports dt_tracking as a sibling script
    spec = importlib.util.spec_from_file_location("ant_control", ROOT / "benchmarks" / "ant_control.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture
def tiny_run(tmp_path, fake_data, monkeypatch):
    monkeypatch.setattr(evaluate, "load_prompts", fake_data.load_prompts)
    cfg = make_config(overrides=[f"runs_dir={tmp_path}/runs", f"data_dir={tmp_path}/data", "name=tiny", *TINY])
    return load_run(loop.train(cfg, progress=False))


def test_a_pass_through_wrapper_changes_nothing_and_sees_every_step(tiny_run):
    model, cfg, info = tiny_run
    ecfg = make_config(overrides=["eval.episodes=2", "eval.seeds=[0,1]"]).eval
    plain = evaluate.evaluate_model(model, cfg, info, ecfg)
    recs = []

    def wrap(pol):
        recs.append(_tracking().Recorder(pol))
        return recs[-1]

    wrapped = evaluate.evaluate_model(model, cfg, info, ecfg, wrap_policy=wrap)
    assert [s["per_task"] for s in wrapped["seeds"]] == [s["per_task"] for s in plain["seeds"]]
    assert wrapped["mean"] == plain["mean"] and wrapped["timing"]["fast"] == plain["timing"]["fast"] is True
    fam = get_family("point_robot")
    assert len(recs) == 2  # one per eval seed
    for r, seed in zip(recs, wrapped["seeds"], strict=True):
        obs = np.stack(r.obs)
        n = len(fam.test_tasks) * 2
        assert obs.shape == (fam.max_episode_steps, n, 2)
        np.testing.assert_allclose(obs[0], 0.0)  # point_robot starts at the origin
        assert np.stack(r.actions).shape == (fam.max_episode_steps, n, 2)
        returns = np.stack(r.rewards).sum(0).reshape(len(fam.test_tasks), 2).mean(1)  # [tasks]
        np.testing.assert_allclose(returns, [seed["per_task"][t] for t in fam.test_tasks], rtol=1e-5)


def test_the_wrapped_policy_is_the_one_rolled_out(tiny_run):
    model, cfg, info = tiny_run
    ecfg = make_config(overrides=["eval.episodes=2", "eval.seeds=[3]"]).eval
    fam = get_family("point_robot")
    res = evaluate.evaluate_model(model, cfg, info, ecfg, wrap_policy=lambda pol: ConstantPolicy([0.0, 0.0]))
    still = run_batched(fam, fam.test_tasks, 2, ConstantPolicy([0.0, 0.0]), seed=3)
    assert res["mean"] == pytest.approx(still.score)
    goals = [np.linalg.norm(fam.task_params(t)["goal"]) for t in fam.test_tasks]
    assert res["mean"] == pytest.approx(-fam.max_episode_steps * np.mean(goals), rel=1e-5)  # stood at the origin


def test_tracking_velocity_is_the_torso_x_difference_over_dt():
    T, dt = 6, 0.05
    obs = np.zeros((T, 2, 20))
    obs[:, 0, 17] = 0.1 * np.arange(T)  # env 0: 2 m/s throughout
    obs[:, 1, 17] = 0.05 * np.arange(T) ** 2  # env 1: v_t = (2t + 1) m/s, t = 0..4
    v, err = _tracking().speeds(obs, np.array([1.5, 3.0]), dt)
    np.testing.assert_allclose(v, [2.0, 5.0])
    np.testing.assert_allclose(err, [0.5, np.mean(np.abs(np.array([1, 3, 5, 7, 9]) - 3.0))])


def test_dataset_max_conditions_each_test_task_on_its_best_offline_return(tiny_run, fake_data, monkeypatch):
    """Meta-DT's target: per test task, the highest episode return of its offline data (the run's quality),
    one initial return-to-go per env; the values go into the result."""
    monkeypatch.setattr(evaluate, "load_episodes", fake_data.load_episodes)
    model, cfg, info = tiny_run
    fam = get_family("point_robot")
    eps = fake_data.load_episodes(cfg.data_dir, fam, cfg.train.quality, fam.test_tasks)
    best = {t: max(float(e.rewards.sum()) for e in eps[t]) for t in fam.test_tasks}
    assert len(set(best.values())) == len(best)  # the tasks' maxima differ, so a mix-up would show
    seen = []
    ecfg = make_config(overrides=["eval.episodes=2", "eval.seeds=[0]", "eval.target=dataset_max"]).eval
    res = evaluate.evaluate_model(model, cfg, info, ecfg, wrap_policy=lambda p: seen.append(p) or p)
    assert res["target"] == "dataset_max"
    assert res["targets"] == {str(t): pytest.approx(v) for t, v in best.items()}
    per_env = np.repeat([best[t] for t in fam.test_tasks], 2)  # tasks x episodes, task-major
    np.testing.assert_allclose(seen[0].target, per_env, rtol=1e-6)
    seen[0].reset(len(per_env))
    np.testing.assert_allclose(seen[0].rtg[:, 0], per_env / info.rtg_scale, rtol=1e-6)
    fixed = evaluate.evaluate_model(model, cfg, info, make_config(overrides=["eval.episodes=2", "eval.seeds=[0]"]).eval)
    assert fixed["target"] == fam.eval_target and "targets" not in fixed


def test_ant_control_splits_a_return_into_progress_control_cost_and_survival(monkeypatch):
    mod = _ant_control(monkeypatch)
    T = 200
    a = np.zeros((T, 2, 8))
    a[:, 0] = 0.5  # env 0: ||a||^2 = 2 every step, control cost 0.5 * 2 * 200 = 200
    a[:, 1, 0] = 1.0  # env 1: one saturated entry of 8, ||a||^2 = 1, control cost 100
    v = np.stack([np.full(T, 1.5), np.linspace(-1.0, 1.0, T)], axis=1)  # progress along the goal [T, 2]
    r = v - 0.5 * np.sum(np.square(a), axis=2) + 1.0
    out = mod.split(a, r)
    assert out["forward"] == pytest.approx((1.5 * T + 0.0) / 2)
    assert out["ctrl_cost"] == pytest.approx((200 + 100) / 2)
    assert out["return"] == pytest.approx(out["forward"] - out["ctrl_cost"] + T)
    assert out["sq_action"] == pytest.approx(1.5)
    assert out["saturated"] == pytest.approx(1 / 16)


LPDT_FORM = ["model.backbone.kind=pretrained", "model.backbone.lm=smollm2-135m", "model.reg=classifier"]


@pytest.mark.parametrize(("overrides", "form"), [
    (LPDT_FORM, ("window", "random")),           # LPDT's code: the window's own return-to-go, a random window
    ([], ("episode", "end")),                    # Prompt-DT's: the episode's return-to-go, the window at the end
    (["model.prompt_rtg=window", "model.prompt_window=end"], ("window", "end")),
])
@pytest.mark.parametrize("prompt", ["random", "select"])
def test_the_test_prompt_has_the_form_the_run_trained_on(overrides, form, prompt, monkeypatch):
    """The evaluation's prompt windows are cut as the run's training sampler cut them (model.prompt_rtg /
    prompt_window, ``auto`` resolved per method), for eval.prompt=random and for select's candidates."""
    from lpdt.config import replace
    from lpdt.data.storage import Episode
    from lpdt.methods.dt import learner as dtl
    from lpdt.methods.dt.learner import resolve_prompt_form
    from lpdt.methods.dt.policy import prompt_window
    from lpdt.registry import get_learner

    cfg = make_config(None, ["model.prompt_len=4", *overrides])
    assert resolve_prompt_form(cfg.model) == form
    rng = np.random.default_rng(0)
    ep = Episode(rng.normal(size=(12, 2)).astype(np.float32), rng.normal(size=(12, 2)).astype(np.float32),
                 np.arange(1, 13, dtype=np.float32), 45)  # rewards 1..12: every window and rtg mode differs
    forms = {(r, w): prompt_window(ep, 4, np.random.default_rng(5), r, w)
             for r in ("window", "episode") for w in ("random", "end")}
    assert len({tuple(f["rtg"]) for f in forms.values()}) == 4
    ecfg = replace(cfg.eval, prompt=prompt, select_candidates=1)
    if prompt == "select":  # one candidate: the chosen prompt is it, whatever its online score
        monkeypatch.setattr(dtl, "select_prompts", lambda fam, tasks, cands, *a, **k: type(
            "Sel", (), {"chosen": {t: c[0] for t, c in cands.items()}, "online_episodes": 0, "index": {},
                        "scores": {}})())
    got = get_learner(cfg).test_prompts(None, cfg, ecfg, None, {45: [ep]}, [45], np.random.default_rng(5), 0,
                                        None, None, 0.0, None, None)
    want = forms[form]
    assert got.windows[45]["rtg"].tolist() == want["rtg"].tolist()
    assert got.windows[45]["timesteps"].tolist() == want["timesteps"].tolist()


def test_an_evaluation_with_other_settings_keeps_the_runs_own(tmp_path, fake_data, monkeypatch, capsys):
    """The run's own evaluation (eval/last.json, its config's eval section) is only ever written by an evaluation
    with those settings; a quick one (fewer episodes, other seeds, another target) goes to its own labelled file,
    said on stderr; an explicit eval.label names it; options that do not change the measurement do not count."""
    from lpdt.config import replace
    from lpdt.eval.evaluate import settings_label

    monkeypatch.setattr(evaluate, "load_prompts", fake_data.load_prompts)
    cfg = make_config(overrides=[f"runs_dir={tmp_path}/runs", f"data_dir={tmp_path}/data", "name=r", *TINY,
                                 "eval.episodes=2", "eval.seeds=[0,1]"])
    run = loop.train(cfg, progress=False)
    own = evaluate.evaluate_run(run)
    saved = json.loads((run / "eval" / "last.json").read_text())
    assert (saved["mean"], saved["step"]) == (own["mean"], cfg.train.steps) and len(saved["seeds"]) == 2
    before = (run / "eval" / "last.json").read_text()
    quick = evaluate.evaluate_run(run, replace(cfg.eval, episodes=1, seeds=(3,)))
    assert (run / "eval" / "last.json").read_text() == before  # the run's own evaluation is kept
    got = json.loads((run / "eval" / "last_episodes1-seeds3.json").read_text())
    assert (got["mean"], got["episodes"], [x["seed"] for x in got["seeds"]]) == (quick["mean"], 1, [3])
    assert "episodes: 2 -> 1; seeds: [0,1] -> [3]" in capsys.readouterr().err
    evaluate.evaluate_run(run, replace(cfg.eval, episodes=1, label="mine"))
    assert (run / "eval" / "last_mine.json").is_file() and (run / "eval" / "last.json").read_text() == before
    evaluate.evaluate_run(run, replace(cfg.eval, vector_env="async", fast=False))  # same measurement: the own file
    assert sorted(p.name for p in (run / "eval").iterdir()) == ["last.json", "last_episodes1-seeds3.json",
                                                                 "last_mine.json"]
    assert settings_label(["target: None -> 1500.0"]) == "target1500.0"
    assert settings_label([f"seeds: [0] -> [{','.join(map(str, range(40)))}]"]).startswith("settings-")


def test_the_report_notes_an_evaluation_older_than_the_runs_newest_checkpoint(tmp_path, fake_data, monkeypatch):
    from lpdt.report.load import load_runs

    monkeypatch.setattr(evaluate, "load_prompts", fake_data.load_prompts)
    cfg = make_config(overrides=[f"runs_dir={tmp_path}/runs", f"data_dir={tmp_path}/data", "name=r", *TINY])
    run = loop.train(cfg, progress=False)
    evaluate.evaluate_run(run)
    assert not [n for n in load_runs([run.parent]).notes if "trained on" in n]
    loop.train(loop.resume_config(run, [f"train.steps={cfg.train.steps + 2}"]), resume=True, progress=False)
    (note,) = [n for n in load_runs([run.parent]).notes if "trained on" in n]
    assert f"evaluates step {cfg.train.steps}, but the run has trained on to step {cfg.train.steps + 2}" in note


def test_eval_of_a_trained_run_without_its_checkpoints_says_so_not_train_it(tmp_path, fake_data, monkeypatch,
                                                                            capsys):
    """A copy of a run's small files (results/): trained, evaluated, no checkpoints: the error says that."""
    import shutil

    from lpdt.cli import main

    monkeypatch.setattr(evaluate, "load_prompts", fake_data.load_prompts)
    cfg = make_config(overrides=[f"runs_dir={tmp_path}/runs", f"data_dir={tmp_path}/data", "name=r", *TINY])
    run = loop.train(cfg, progress=False)
    evaluate.evaluate_run(run)
    shutil.rmtree(run / "checkpoints")
    (tmp_path / "data" / "point_robot").mkdir(parents=True)
    assert main(["eval", str(run)]) == 2
    err = capsys.readouterr().err
    assert "was trained (metrics.jsonl logs" in err and "eval/ holds last.json" in err
    assert "its checkpoints are not in this folder" in err and "train it with" not in err
    fresh = tmp_path / "runs" / "fresh"
    fresh.mkdir()
    from lpdt.runs.checkpoint import find_checkpoint

    with pytest.raises(Exception, match="has no checkpoint yet; train it"):
        find_checkpoint(fresh)


def test_an_evaluations_progress_bar_shows_its_steps_and_changes_nothing(tmp_path, fake_data, monkeypatch, capsys):
    monkeypatch.setattr(evaluate, "load_prompts", fake_data.load_prompts)
    cfg = make_config(overrides=[f"runs_dir={tmp_path}/runs", f"data_dir={tmp_path}/data", "name=r", *TINY,
                                 "eval.episodes=1", "eval.seeds=[0,1]"])
    run = loop.train(cfg, progress=False)
    capsys.readouterr()
    shown = evaluate.evaluate_run(run, save=False, progress=True)
    err = capsys.readouterr().err
    assert "eval 5 tasks x 1" in err and "40/40" in err  # 2 seeds x Point-robot's 20 steps
    quiet = evaluate.evaluate_run(run, save=False)
    assert [s["per_task"] for s in shown["seeds"]] == [s["per_task"] for s in quiet["seeds"]]
    assert capsys.readouterr().err == ""
