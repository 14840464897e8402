"""lpdt tune: held-out training tasks, the selection score apart from the reported evaluation, the picks, and a
study sweep run at them."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

import lpdt.sweep as sw
from lpdt.cli import main
from lpdt.config import make_config
from lpdt.envs import get_family
from lpdt.errors import ConfigError
from lpdt.runs import config_hash
from lpdt.tune import TuneSpec, parse_tune, pick, picked_overrides, selection_overrides

from .test_sweep import TINY

TUNE = {"grid": {"train.lr": [1e-3, 3e-4], "train.warmup_steps": [1]}, "holdout": 5, "seeds": [100]}


def write(tmp_path: Path, name: str, **spec) -> Path:
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump({"name": name, "overrides": [f"runs_dir={tmp_path}/runs", *TINY],
                                    "sweep": {"executor": "serial"}, **spec}))
    return path


# --------------------------------------------------------------------------- held-out training tasks


def test_holdout_tasks_are_evenly_spaced_training_tasks_and_never_test_tasks():
    pr = get_family("point_robot")
    assert pr.train_tasks == list(range(45)) and pr.test_tasks == list(range(45, 50))
    assert pr.holdout_tasks(5) == [4, 13, 22, 31, 40]  # the middle of each ninth: (i + 0.5) * 45 / 5
    assert pr.holdout_tasks(0) == []
    assert pr.training_tasks(5) == [t for t in range(45) if t not in (4, 13, 22, 31, 40)]
    assert pr.training_tasks(0) == list(range(45))
    with pytest.raises(ConfigError, match="at least 2 must remain.*at most 43"):
        pr.holdout_tasks(44)
    with pytest.raises(ConfigError, match="also its test tasks.*evaluation seeds"):
        get_family("cheetah_dir").holdout_tasks(1)


def test_a_run_with_holdout_trains_without_those_tasks_and_is_scored_on_them(tmp_path, point_data):
    from lpdt.config import replace
    from lpdt.eval.evaluate import evaluate_run
    from lpdt.train.loop import train

    cfg = make_config(None, [f"runs_dir={tmp_path}", "name=h", *TINY, "model.reg=classifier", "train.holdout=5"])
    run = train(cfg)
    info = json.loads((run / "run.json").read_text())
    assert info["train_tasks"] == get_family("point_robot").training_tasks(5)  # 40 tasks: the classifier's classes
    res = evaluate_run(run, replace(cfg.eval, tasks="holdout", seeds=(100,)), save=False)
    assert res["tasks"] == [4, 13, 22, 31, 40] and res["task_set"] == "holdout" and res["holdout"] == 5
    assert sorted(int(t) for t in res["seeds"][0]["per_task"]) == [4, 13, 22, 31, 40]
    assert [s["seed"] for s in res["seeds"]] == [100]
    assert evaluate_run(run, save=False)["tasks"] == [45, 46, 47, 48, 49] and "task_set" not in res["seeds"][0]


def test_eval_on_holdout_of_a_run_that_held_none_out_is_one_clear_error(tmp_path, point_data):
    from lpdt.config import replace
    from lpdt.eval.evaluate import evaluate_run
    from lpdt.train.loop import train

    cfg = make_config(None, [f"runs_dir={tmp_path}", "name=n", *TINY])
    run = train(cfg)
    with pytest.raises(ConfigError, match=r"held none out \(train.holdout=0\)"):
        evaluate_run(run, replace(cfg.eval, tasks="holdout"), save=False)


def test_the_new_options_at_their_defaults_rename_no_run():
    cfg = make_config(None, TINY)
    assert config_hash(cfg) == config_hash(make_config(None, [*TINY, "train.holdout=0", "eval.tasks=test"]))
    assert config_hash(cfg) != config_hash(make_config(None, [*TINY, "train.holdout=5"]))


# --------------------------------------------------------------------------- the tuning sweep


def test_a_tuning_sweep_trains_each_cell_at_every_setting_scored_apart_from_the_report(tmp_path):
    path = write(tmp_path, "tune", tune=TUNE,
                 grid={"method": ["prompt-dt"], "family": ["point_robot", "cheetah_dir"], "train.seed": [0, 1]})
    sweep = sw.load_sweep(path)
    assert sweep.tune is not None and sweep.tune.keys == ("train.lr", "train.warmup_steps")
    assert len(sweep.cells) == 2 * 2 * 2
    for c in sweep.cells:
        cfg = c.config
        assert c.values["train.lr"] == cfg.train.lr and cfg.train.warmup_steps == 1
        assert cfg.eval.seeds == (100,)  # not the reported seeds (TINY's eval.seeds=[0])
        if cfg.family == "point_robot":  # its test tasks are not training tasks: 5 of them held out, scored on
            assert cfg.train.holdout == 5 and cfg.eval.tasks == "holdout"
        else:  # Cheetah-dir's test tasks are its training tasks: all trained on, scored at other seeds
            assert cfg.train.holdout == 0 and cfg.eval.tasks == "test"
    # the settings name different cells; sweep.only selects a setting like any grid value
    assert len({c.config.name for c in sweep.cells}) == 8
    only = sw.select_cells(sw.load_sweep(path, ["sweep.only=train.lr=0.0003"]))
    assert len(only) == 4 and {c.config.train.lr for c in only} == {3e-4}


@pytest.mark.parametrize(("tune", "needle"), [
    ({**TUNE, "seeds": [0]}, r"share \[0\] with the reported eval.seeds"),
    ({**TUNE, "holdout": 44}, "at most 43"),
    ({"grid": {"train.seed": [0, 1]}}, "not method, family or the training seed"),
    ({"grid": {"train.lr": []}}, "non-empty list"),
    ({**TUNE, "nope": 1}, "unknown tune key"),
    ({**TUNE, "holdout": 0}, "whole number >= 1"),
    ({"grid": {"train.seeds": [1]}}, "unknown config key 'train.seeds'"),
])
def test_bad_tune_sections_are_one_clear_error(tmp_path, tune, needle):
    path = write(tmp_path, "bad", tune=tune, grid={"method": ["prompt-dt"], "train.seed": [0]})
    with pytest.raises(ConfigError, match=needle):
        sw.load_sweep(path)


def test_a_tuned_key_in_both_grids_is_refused(tmp_path):
    path = write(tmp_path, "both", tune=TUNE, grid={"method": ["prompt-dt"], "train.lr": [1e-3]})
    with pytest.raises(ConfigError, match="in both grid and tune.grid"):
        sw.load_sweep(path)


def test_selection_overrides_put_the_score_on_held_out_tasks_or_other_seeds():
    spec = TuneSpec({"train.lr": [1e-3]}, holdout=3, seeds=(7, 8), episodes=2)
    pr = make_config(None, ["eval.seeds=[0,1,2]"])
    assert selection_overrides(spec, pr) == ["eval.seeds=[7, 8]", "eval.episodes=2", "train.holdout=3",
                                             "eval.tasks=holdout"]
    cd = make_config(None, ["family=cheetah_dir"])
    assert selection_overrides(spec, cd) == ["eval.seeds=[7, 8]", "eval.episodes=2"]
    assert parse_tune({"grid": {"train.lr": [1]}}, "x").seeds == (100, 101, 102)


# --------------------------------------------------------------------------- the picks


def rows(scores):
    """{setting lr: [score per seed]} of one group -> pick()'s rows."""
    return [{"group": {"method": "m", "family": "f"}, "setting": {"train.lr": lr}, "seed": s, "score": v}
            for lr, vals in scores.items() for s, v in enumerate(vals)]


def test_pick_takes_the_best_mean_over_training_seeds():
    spec = TuneSpec({"train.lr": [1e-4, 3e-4, 1e-3]})
    (g,) = pick(rows({1e-4: [10.0, 30.0], 3e-4: [25.0, 24.0], 1e-3: [50.0, -40.0]}), spec)
    assert g["pick"] == {"train.lr": 3e-4} and g["missing"] == 0 and g["seeds"] == [0, 1]
    means = {s["setting"]["train.lr"]: (s["mean"], s["std"]) for s in g["settings"]}
    assert means == {1e-4: (20.0, 10.0), 3e-4: (24.5, 0.5), 1e-3: (5.0, 45.0)}
    # a tie goes to the earlier setting in the grid's order, whatever the rows' order
    (g,) = pick(list(reversed(rows({1e-4: [1.0], 3e-4: [1.0], 1e-3: [0.0]}))), spec)
    assert g["pick"] == {"train.lr": 1e-4}


def test_a_group_with_cells_left_is_not_picked():
    spec = TuneSpec({"train.lr": [1e-4, 3e-4, 1e-3]})
    (g,) = pick(rows({1e-4: [10.0, None], 3e-4: [99.0, 99.0]}), spec)  # one cell not done, one setting not run
    assert g["pick"] is None and g["missing"] == 1 + 2


def test_picked_overrides_match_a_cells_group_and_refuse_what_was_not_tuned(tmp_path):
    picks = {"sweep_file": "t.yaml", "grid": {"train.lr": [1e-3, 3e-4]}, "groups": [
        {"group": {"method": "prompt-dt", "family": "point_robot", "train.quality": "expert", "train.ratio": 1.0},
         "pick": {"train.lr": 3e-4}},
        {"group": {"method": "prompt-dt", "family": "point_robot", "train.quality": "expert", "train.ratio": 0.1},
         "pick": None, "missing": 2}]}
    cfg = make_config(None, [])
    assert picked_overrides(picks, Path("p"), "prompt-dt", {}, cfg, ["method"]) == ["train.lr=0.0003"]
    with pytest.raises(ConfigError, match="not picked a setting.*2 tuning"):
        picked_overrides(picks, Path("p"), "prompt-dt", {}, make_config(None, ["train.ratio=0.1"]), ["method"])
    with pytest.raises(ConfigError, match="no pick for"):
        picked_overrides(picks, Path("p"), "lpdt-classifier", {}, cfg, ["method"])
    with pytest.raises(ConfigError, match="grid also varies"):
        picked_overrides(picks, Path("p"), "prompt-dt", {}, cfg, ["method", "train.lr"])


def test_lpdt_tune_runs_picks_and_a_study_sweep_runs_at_the_picks(tmp_path, fake_data, monkeypatch, capsys):
    import lpdt.eval.evaluate as ev

    monkeypatch.setattr(ev, "load_prompts", fake_data.load_prompts)
    tune_file = write(tmp_path, "tune", tune=TUNE, grid={"method": ["prompt-dt"], "train.seed": [0]})
    assert main(["tune", "-c", str(tune_file)]) == 0
    out = capsys.readouterr().out
    picks = json.loads((tmp_path / "runs" / "tune" / "tune.json").read_text())
    (g,) = picks["groups"]
    assert g["group"] == {"method": "prompt-dt", "family": "point_robot", "train.quality": "expert",
                          "train.ratio": 1.0}
    # each recorded score is its cell's own evaluation: on the 5 held-out tasks at the selection seed
    for cell in sw.load_sweep(tune_file).cells:
        ev_file = json.loads((cell.run_dir / "eval" / "last.json").read_text())
        assert ev_file["tasks"] == [4, 13, 22, 31, 40] and [s["seed"] for s in ev_file["seeds"]] == [100]
        (s,) = [s for s in g["settings"] if s["setting"]["train.lr"] == cell.config.train.lr]
        assert s["scores"] == {"0": ev_file["mean"]}
    best = max(g["settings"], key=lambda s: s["mean"])
    assert g["pick"] == best["setting"] and "**pick**" in out and "1 of 1 groups picked" in out
    # the study sweep: its cell trains at the pick, on every training task, scored on the test tasks
    study = write(tmp_path, "study", tuned=str(tmp_path / "runs" / "tune" / "tune.json"),
                  grid={"method": ["prompt-dt"], "train.seed": [0, 1]})
    for c in sw.load_sweep(study).cells:
        assert c.config.train.lr == g["pick"]["train.lr"] and c.config.train.warmup_steps == 1
        assert c.config.train.holdout == 0 and c.config.eval.tasks == "test" and c.config.eval.seeds == (0,)
    # --pick alone trains nothing and writes the same picks
    import lpdt.train.loop as loop

    monkeypatch.setattr(loop, "train", lambda *a, **k: pytest.fail("--pick trained"))
    assert main(["tune", "-c", str(tune_file), "--pick", "--out", str(tmp_path / "again.json")]) == 0
    assert json.loads((tmp_path / "again.json").read_text())["groups"] == picks["groups"]


def test_lpdt_tune_on_a_sweep_without_tune_says_what_to_add(tmp_path, capsys):
    path = write(tmp_path, "plain", grid={"method": ["prompt-dt"]})
    assert main(["tune", "-c", str(path)]) != 0
    assert "has no tune: section" in capsys.readouterr().err
