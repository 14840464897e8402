"""The CLI end to end with tiny budgets: collect -> train -> resume -> eval -> report, and the demo."""

import importlib.util
import json

import pytest

from lpdt.cli import main

TINY_COLLECT = ["collect.sac_steps=60", "collect.learning_starts=20", "collect.checkpoint_every=30",
                "collect.episodes=3", "collect.prompt_episodes=2", "collect.executor=serial",
                "collect.checkpoint_eval_episodes=1", "collect.batch_size=32"]
TINY_TRAIN = ["train.steps=4", "train.batch_per_task=1", "train.warmup_steps=2", "train.log_every=2",
              "train.ckpt_every=2", "model.backbone.n_layer=1", "model.backbone.hidden=24", "model.backbone.n_head=3",
              "model.context_len=4", "model.prompt_len=2"]


@pytest.mark.slow
def test_whole_pipeline_through_the_cli(tmp_path, capsys):
    data, runs = f"data_dir={tmp_path}/data", f"runs_dir={tmp_path}/runs"
    assert main(["collect", data, *TINY_COLLECT]) == 0
    manifest = json.loads((tmp_path / "data" / "point_robot" / "manifest.json").read_text())
    assert manifest["family"]["test_tasks"] == [45, 46, 47, 48, 49]
    assert main(["collect", data, *TINY_COLLECT]) == 0  # resumes: nothing to do
    assert "skipping 50" in capsys.readouterr().out

    assert main(["train", data, runs, "name=r_s0", "model.reg=classifier", *TINY_TRAIN, "eval.episodes=2",
                 "eval.seeds=[0,1]"]) == 0
    run = tmp_path / "runs" / "r_s0"
    assert main(["train", "--resume", str(run), "train.steps=6"]) == 0
    steps = [json.loads(ln)["step"] for ln in (run / "metrics.jsonl").read_text().splitlines()]
    assert steps == [2, 4, 6]
    assert main(["eval", str(run)]) == 0  # the run's own settings (its config's eval section)
    res = json.loads((run / "eval" / "last.json").read_text())
    assert res["tasks"] == [45, 46, 47, 48, 49] and len(res["seeds"]) == 2
    assert sorted(res["references"]["expert"]) == ["45", "46", "47", "48", "49"]  # from the collection's manifest
    if importlib.util.find_spec("PIL") is not None:  # a short video run leaves the evaluation above as it was
        before = (run / "eval" / "last.json").read_text()
        assert main(["eval", str(run), "--video", str(tmp_path / "vid"), "eval.episodes=1", "eval.seeds=[0]"]) == 0
        assert (run / "eval" / "last.json").read_text() == before
        assert len(json.loads((run / "eval" / "last_video.json").read_text())["seeds"]) == 1
        assert len(list((tmp_path / "vid").glob("*.gif"))) == 5
    capsys.readouterr()
    assert main(["report", "--runs-dir", str(tmp_path / "runs")]) == 0
    out = capsys.readouterr().out
    assert "| prompt-dt-classifier | point_robot | expert, 1 | 0.0001, 2, 6 | 1 (0) |" in out  # one training seed
    assert "**Table 1: return on the test tasks (expert data, ratio 1.0)**" in out


def test_bad_input_is_one_error_line(tmp_path, capsys):
    assert main(["train", "trian.steps=3"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "unknown config key 'trian'" in err[0]
    assert main(["collect", "family=nope"]) == 2
    assert "known families" in capsys.readouterr().err
    assert main(["train", f"data_dir={tmp_path}/none", "train.steps=1"]) == 2
    assert "lpdt collect" in capsys.readouterr().err
    assert main(["eval", str(tmp_path / "missing_run")]) == 2
    assert "not a run folder" in capsys.readouterr().err
    assert main(["report", "--runs-dir", str(tmp_path)]) == 2
    assert main(["train", "-c", str(tmp_path / "nope.yaml")]) == 2
    assert "not found" in capsys.readouterr().err


def test_config_command_prints_fields_and_resolved_yaml(capsys):
    assert main(["config", "--fields"]) == 0
    out = capsys.readouterr().out
    assert "train.lm_lr = None" in out and "model.backbone.lora_r = 16" in out
    assert main(["config", "model.reg=infonce"]) == 0
    assert "reg: infonce" in capsys.readouterr().out


@pytest.mark.slow
def test_demo_runs_offline_with_tiny_budgets(tmp_path, capsys):
    assert main(["demo", "--out", str(tmp_path), *TINY_COLLECT, *TINY_TRAIN, "eval.episodes=2", "eval.seeds=[0]"]) == 0
    out = capsys.readouterr().out
    for row in ("Prompt-DT (trained here)", "LPDT (SmolLM2-135M 4-bit, 1 layer, LoRA, classifier) (trained here)",
                "Random policy", "Behaviour data"):
        assert row in out
    assert "paper: 2000" in out and "smaller than the paper's" in out and "does not test the paper's claim" in out
    summary = json.loads((tmp_path / "runs" / "demo_summary.json").read_text())
    # the printed table is the saved summary, and the Prompt-DT row is the run's own eval file
    for key in ("prompt_dt", "lpdt", "random", "behaviour"):
        assert f"{summary[key]['mean']:.2f} ± {summary[key]['std']:.2f}" in out
    saved = json.loads((tmp_path / "runs" / "demo_prompt-dt" / "eval" / "last.json").read_text())
    assert saved["mean"] == pytest.approx(summary["prompt_dt"]["mean"])


def test_help_is_short_and_points_to_the_keys_of_the_sections_a_command_reads(capsys):
    """Each command's --help shows its own options and names the config sections it reads; the keys themselves
    (about 300) are in `lpdt config --fields SECTION`, sweep.* included."""
    from lpdt.cli import keys_help

    for cmd in ("collect", "train", "eval", "sweep", "tune", "report", "demo", "config"):
        with pytest.raises(SystemExit):
            main([cmd, "--help"])
        out = capsys.readouterr().out
        assert len(out.splitlines()) < 60, f"lpdt {cmd} --help prints {len(out.splitlines())} lines"
    text = keys_help("train")
    assert "in the sections model, train, eval" in text and "lpdt config --fields model train" in text
    assert "collect" not in text.split("(any of")[0]  # train does not read the collect section
    assert "in the sections collect and the top-level data_dir, device, family, family_tasks" in keys_help("collect")
    with pytest.raises(SystemExit):
        main(["sweep", "--help"])
    assert "sweep.only=" in capsys.readouterr().out
    assert main(["config", "--fields", "train", "sweep"]) == 0
    out = capsys.readouterr().out
    assert "train.lr = 0.0001  [>0]" in out and "sweep.only = None" in out and "sweep.workers = 1" in out
    assert "eval.episodes" not in out and "model." not in out
    assert main(["config", "--fields", "model.backbone"]) == 0
    out = capsys.readouterr().out
    assert "model.backbone.finetune = 'lora'  [one of lora, full, frozen]" in out and "train.lr" not in out
    assert main(["config", "--fields", "top"]) == 0
    assert "family = 'point_robot'" in capsys.readouterr().out
    assert main(["config", "--fields", "nope"]) == 2
    assert "no section 'nope'; sections: top, collect" in capsys.readouterr().err


def test_dashed_config_keys_get_a_hint(capsys):
    assert main(["train", "--train.steps", "100"]) == 2
    err = capsys.readouterr().err.strip()
    assert err == "error: config keys are set as KEY=VALUE: write train.steps=100 (not --train.steps ...)"
    assert main(["collect", "--family=cheetah_vel"]) == 2
    assert "family=cheetah_vel" in capsys.readouterr().err
    # a real flag is not a config key, even when it shares a section's name (`lpdt train --eval`)
    from lpdt.cli import _hint_dashed_keys, _option_strings, build_parser

    flags = _option_strings(build_parser())
    assert {"--eval", "--config", "--list"} <= flags
    assert _hint_dashed_keys(["train", "--eval", "family=point_robot", "train.steps=1"], flags) is None
    assert _hint_dashed_keys(["train", "--eval.episodes", "5"], flags).startswith("config keys are set")


def test_data_info_verify_export_import_through_the_cli(tmp_path, capsys):
    from tests.data.test_inspect import make_data

    src = make_data(tmp_path / "data")
    d = f"data_dir={src}"
    assert main(["data", "info", d]) == 0
    out = capsys.readouterr().out
    assert "family point_robot" in out and "expert: 2 tasks, 5 episodes, 80 steps" in out
    assert "SAC checkpoints chosen" in out and "collection config:" in out
    assert main(["data", "info", "point_robot", d, "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert list(info) == ["point_robot"]
    assert info["point_robot"]["qualities"]["expert"]["per_task"]["3"]["return_max"] == pytest.approx(-2.0)

    assert main(["data", "verify", d]) == 0
    assert "ok: 4 datasets of 1 family checked, 0 problem(s)" in capsys.readouterr().out
    assert main(["data", "export", str(tmp_path / "npz"), d]) == 0
    assert "exported point_robot" in capsys.readouterr().out
    back = f"data_dir={tmp_path / 'back'}"
    assert main(["data", "import", "npz", str(tmp_path / "npz"), "family=point_robot", back]) == 0
    assert "imported 4 datasets (8 episodes) of 2 tasks" in capsys.readouterr().out
    assert main(["data", "info", back, "--json"]) == 0
    again = json.loads(capsys.readouterr().out)["point_robot"]
    keys = ("split", "episodes", "steps", "return_mean", "return_min", "return_max", "checkpoint_step",
            "checkpoint_score")
    for q in ("medium", "expert", "prompt"):
        for t, row in info["point_robot"]["qualities"][q]["per_task"].items():
            assert {k: row.get(k) for k in keys} == {k: again["qualities"][q]["per_task"][t].get(k) for k in keys}
    assert again["checkpoints"] == info["point_robot"]["checkpoints"]  # the records travel in export.json
    assert set(again["references"]["expert"]) == {"3", "47"}

    file = next((tmp_path / "data" / "point_robot").rglob("task-47-expert-v0/data/main_data.hdf5"))
    file.write_bytes(file.read_bytes()[:-64])  # truncated
    assert main(["data", "verify", d]) == 1
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 2 and "task-47-expert-v0: checksum mismatch" in lines[0]
    assert lines[1].startswith("FAILED: 4 datasets of 1 family checked, 1 problem(s)")

    assert main(["data", "info", f"data_dir={tmp_path / 'nothing'}"]) == 2
    assert "no datasets" in capsys.readouterr().err


def test_data_import_metadt_through_the_cli(tmp_path, capsys):
    from tests.data.test_importers import metadt_dir

    src, goals, _ = metadt_dir(tmp_path / "src")
    d = f"data_dir={tmp_path / 'data'}"
    assert main(["data", "import", "metadt", str(src), d]) == 2
    assert "needs the family" in capsys.readouterr().err
    assert main(["data", "import", "metadt", str(src), "family=point_robot", d]) == 2  # seeded goals differ
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "gives task 3 the parameters" in err[0] and "family_tasks=" in err[0]
    tasks = f"family_tasks={src / 'task_goals.npy'}"
    assert main(["data", "import", "metadt", str(src), "family=point_robot", tasks, d, "--quality", "expert"]) == 0
    cap = capsys.readouterr()
    assert "warning: importing pickles from" in cap.err and "unpickling can execute arbitrary code" in cap.err
    assert "imported 4 datasets (10 episodes) of 2 tasks" in cap.out and "references of 2 tasks" in cap.out
    assert main(["data", "verify", d]) == 0


def _one_error(capsys) -> str:
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error: "), err
    return err[0]


def test_overrides_anywhere_on_the_line(tmp_path, capsys):
    """KEY=VALUE after a flag (``lpdt train -c PRESET --eval eval.episodes=2``), split around flags, for every
    command; they keep their order; anything else is still refused."""
    from lpdt.cli import _parse, build_parser

    p = build_parser()
    args = _parse(p, ["train", "train.steps=3", "--eval", "-c", "P", "eval.episodes=2", "train.steps=4"])
    assert args.eval and args.config == "P" and args.overrides == ["train.steps=3", "eval.episodes=2", "train.steps=4"]
    args = _parse(p, ["sweep", "a.b=1", "-c", "S", "--list", "sweep.workers=2"])
    assert args.list and args.overrides == ["a.b=1", "sweep.workers=2"]
    args = _parse(p, ["data", "info", "point_robot", "--json", "cheetah_vel", "data_dir=d"])
    assert args.json and args.items == ["point_robot", "cheetah_vel", "data_dir=d"]
    preset = "configs/cpu/point_robot.yaml"
    assert main(["config", "train.steps=3", "-c", preset, "--fields"]) == 2  # --fields takes sections
    assert "takes section names (train, model.backbone, sweep ...), not overrides: train.steps=3" in \
        capsys.readouterr().err
    assert main(["config", "train.steps=3", "-c", preset, "train.lr=0.5"]) == 0
    out = capsys.readouterr().out
    assert "steps: 3" in out and "lr: 0.5" in out
    for argv, stray in ((["train", "a.b=1", "-c", preset, "--nope", "c.d=2"], "--nope"), (["families", "x=1"], "x=1")):
        with pytest.raises(SystemExit) as e:
            main(argv)
        assert e.value.code == 2 and f"unrecognized arguments: {stray}" in capsys.readouterr().err


def test_new_user_mistakes_get_one_line_with_the_fix(tmp_path, capsys):
    assert main(["eval"]) == 2
    assert "needs the run folder to evaluate: lpdt eval runs/<name>" in _one_error(capsys)
    assert main(["config", "family=point_robto"]) == 2
    assert "did you mean point_robot?" in _one_error(capsys)
    assert main(["report", "--target", "pointrobot=-10", "--runs-dir", str(tmp_path)]) == 2
    assert "unknown --target family 'pointrobot'; did you mean point_robot?" in _one_error(capsys)
    assert main(["report", f"runs_dir={tmp_path / 'moved'}"]) == 2  # taken like --runs-dir
    assert f"skipped: {tmp_path / 'moved'}: no such folder of runs" in capsys.readouterr().err
    assert main(["report", "train.steps=3"]) == 2
    assert "takes only runs_dir=DIR" in _one_error(capsys)
    assert main(["sweep", "-c", str(tmp_path / "nope.yaml")]) == 2
    assert "sweep files live in configs/sweeps/" in _one_error(capsys)


def test_resume_with_a_preset_is_refused(tmp_path, capsys):
    assert main(["train", "--resume", str(tmp_path / "r"), "-c", "configs/cpu/point_robot.yaml"]) == 2
    assert "-c configs/cpu/point_robot.yaml would be ignored: drop -c" in _one_error(capsys)


def test_eval_takes_data_dir_and_names_it_when_the_data_moved(tmp_path, capsys, point_data, monkeypatch):
    import lpdt.eval.evaluate as ev
    import lpdt.train.loop as loop
    from lpdt.config import make_config

    run = loop.train(make_config(overrides=[f"runs_dir={tmp_path}/runs", f"data_dir={tmp_path}/gone", "name=r",
                                            *TINY_TRAIN]), progress=False)
    assert main(["eval", str(run), "eval.episodes=1", "eval.seeds=[0]"]) == 2
    err = _one_error(capsys)
    assert f"no point_robot data under '{tmp_path}/gone'" in err and f"lpdt eval {run} data_dir=NEW" in err
    seen = []
    prompts = ev.load_prompts
    monkeypatch.setattr(ev, "load_prompts", lambda d, f, ts: seen.append(d) or prompts(d, f, ts))
    (tmp_path / "moved" / "point_robot").mkdir(parents=True)
    assert main(["eval", "eval.episodes=1", str(run), f"data_dir={tmp_path}/moved", "eval.seeds=[0]"]) == 0
    assert seen == [f"{tmp_path}/moved"] and (run / "eval" / "last_episodes1-seeds0.json").is_file()
