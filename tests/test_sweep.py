"""lpdt sweep: the grid, precedence of overrides, resume / skip / refuse, and a real Ray run."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

import lpdt.sweep as sw
from lpdt.cli import main
from lpdt.errors import ConfigError

TINY = ["train.steps=4", "train.batch_per_task=1", "train.warmup_steps=1", "train.log_every=1", "train.ckpt_every=2",
        "model.backbone.n_layer=1", "model.backbone.hidden=24", "model.backbone.n_head=3", "model.context_len=4",
        "model.prompt_len=2", "eval.episodes=1", "eval.seeds=[0]"]


def write_sweep(tmp_path: Path, **over) -> Path:
    spec = {"name": "t", "overrides": [f"runs_dir={tmp_path}/runs", *TINY],
            "methods": {"wide": ["model.backbone.kind=scratch", "model.backbone.hidden=36", "model.reg=classifier"]},
            "grid": {"method": ["prompt-dt", "wide"], "train.seed": [0, 1]}, "sweep": {"executor": "serial"}}
    spec.update(over)
    path = tmp_path / "sweep.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def test_grid_names_and_precedence(tmp_path):
    s = sw.load_sweep(write_sweep(tmp_path), ["train.lr=0.005", "sweep.workers=3"])
    assert len(s.cells) == 4 and s.options.workers == 3 and s.options.executor == "serial"
    names = [c.config.name for c in s.cells]
    assert len(set(names)) == 4 and all(n.startswith(("prompt-dt_point_robot", "wide_point_robot")) for n in names)
    wide = [c for c in s.cells if c.method == "wide"]
    assert all(c.config.model.backbone.hidden == 36 and c.config.model.reg == "classifier" for c in wide)
    assert all(c.config.train.lr == 0.005 for c in s.cells)  # the command line wins
    assert {c.config.train.seed for c in wide} == {0, 1}
    assert all(Path(c.config.runs_dir) == tmp_path / "runs" / "t" for c in s.cells)
    # seeds of one method share the config hash; methods do not
    stems = {n.rsplit("_s", 1)[0] for n in names}
    assert len(stems) == 2


@pytest.mark.parametrize(("over", "needle"), [
    ({"grid": {"method": ["nope"]}}, "unknown method"),
    ({"grid": {"train.seed": [0]}}, "'method' list"),
    ({"sweep": {"executor": "gpu"}}, "sweep.executor"),
    ({"colour": "red"}, "unknown key"),
    ({"overrides": ["train.steps=0"]}, "train.steps"),
    ({"grid": {"method": ["prompt-dt", "prompt-dt"]}}, "same config"),
])
def test_bad_sweep_files(tmp_path, over, needle):
    with pytest.raises(ConfigError, match=needle):
        sw.load_sweep(write_sweep(tmp_path, **over))


def test_run_skip_resume_refuse(tmp_path, fake_data, monkeypatch):
    import lpdt.eval.evaluate as ev
    import lpdt.train.loop as loop

    monkeypatch.setattr(ev, "load_prompts", fake_data.load_prompts)
    path = write_sweep(tmp_path)
    out = sw.run_sweep(sw.load_sweep(path))
    assert [o["state"] for o in out] == ["ran"] * 4
    cells = sw.load_sweep(path).cells
    assert all(sw.cell_state(c) == "done" for c in cells)
    # re-running trains nothing
    with monkeypatch.context() as m:
        m.setattr(loop, "train", lambda *a, **k: pytest.fail("a finished cell was retrained"))
        assert [o["state"] for o in sw.run_sweep(sw.load_sweep(path))] == ["skipped (done)"] * 4
    # a stopped cell (evaluation lost, training cut at its first checkpoint) resumes from it
    run = cells[0].run_dir
    (run / "eval" / "last.json").unlink()
    (run / "checkpoints" / "last.json").write_text(json.dumps({"step": 2, "path": "step_00000002"}))
    out = sw.run_sweep(sw.load_sweep(path))
    assert out[0]["state"] == "ran" and out[0]["resumed_from"] == 2 and out[1]["state"] == "skipped (done)"
    steps = [r["step"] for r in loop.read_metrics(run / "metrics.jsonl") if "loss" in r]
    assert steps == [1, 2, 3, 4]
    # a cell whose saved config differs is refused, naming the key
    with pytest.raises(ConfigError, match="train.steps: 4 -> 6"):
        sw.run_sweep(sw.load_sweep(path, ["train.steps=6"]))
    # a key the saved config lacks (an option newer than the run) counts as its default: still done,
    # but refused where the cell sets it to something else
    saved_path = cells[1].run_dir / "config.yaml"
    saved = yaml.safe_load(saved_path.read_text())
    del saved["collect"]["rollout_noise"]
    saved_path.write_text(yaml.safe_dump(saved))
    assert sw.cell_state(sw.load_sweep(path).cells[1]) == "done"
    with pytest.raises(ConfigError, match="collect.rollout_noise: 1.0 -> 0.25"):
        sw.cell_state(sw.load_sweep(path, ["collect.rollout_noise=0.25"]).cells[1])


def test_extends_takes_the_other_files_keys_under_its_own(tmp_path):
    base = write_sweep(tmp_path)
    child = tmp_path / "arm.yaml"
    narrow = ["model.backbone.kind=scratch", "model.backbone.hidden=12"]
    child.write_text(yaml.safe_dump({"extends": base.name, "grid": {"method": ["wide", "narrow"]},
                                     "methods": {"narrow": narrow}}))
    s = sw.load_sweep(child)
    assert s.name == "t" and [c.method for c in s.cells] == ["wide", "narrow"]  # grid replaced, name kept
    wide, narrow = (c.config.model.backbone.hidden for c in s.cells)
    assert (wide, narrow) == (36, 12)  # methods merged: the base's "wide" and the arm's "narrow"
    assert all(c.config.train.steps == 4 for c in s.cells)  # the base's overrides
    child.write_text(yaml.safe_dump({"extends": "nope.yaml", "grid": {"method": ["wide"]}}))
    with pytest.raises(ConfigError, match="is not a file"):
        sw.load_sweep(child)
    child.write_text(yaml.safe_dump({"extends": "arm.yaml", "grid": {"method": ["wide"]}}))
    with pytest.raises(ConfigError, match="cycle"):
        sw.load_sweep(child)


def test_cli_lists_cells(tmp_path, capsys):
    assert main(["sweep", "-c", str(write_sweep(tmp_path)), "--list"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 4 and all(ln.startswith("new") for ln in lines)
    assert main(["sweep", "-c", str(write_sweep(tmp_path)), "--list", "sweep.only=method=wide,train.seed=1"]) == 0
    (line,) = capsys.readouterr().out.strip().splitlines()
    assert "/wide_point_robot" in line and line.endswith("_s1")
    assert main(["sweep", "-c", str(write_sweep(tmp_path)), "--list", "sweep.only=method=wide|prompt-dt"]) == 0
    assert len(capsys.readouterr().out.strip().splitlines()) == 4
    assert main(["sweep", "-c", str(write_sweep(tmp_path)), "--list", "sweep.only=colour=red"]) == 2
    assert "not among the grid keys" in capsys.readouterr().err
    assert main(["sweep", "-c", str(write_sweep(tmp_path)), "--list", "sweep.only=seed"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
    assert main(["sweep", "-c", str(write_sweep(tmp_path)), "sweep.colour=1"]) == 2


def test_shipped_sweeps_build():
    root = Path(__file__).resolve().parents[1]
    files = sorted((root / "configs" / "sweeps").glob("*.yaml"))
    assert {f.stem for f in files} >= {"smoke", "table1_cpu", "table1_paper", "table2_cpu", "table2_paper",
                                        "table3_cpu", "table3_paper", "table4_cpu", "table4_paper"}
    for f in files:
        s = sw.load_sweep(f)
        assert s.cells, f
    t3 = sw.load_sweep(root / "configs" / "sweeps" / "table3_cpu.yaml")
    assert {c.config.train.ratio for c in t3.cells} == {1.0, 0.5, 0.1, 0.05, 0.01}


def test_cheetah_study_collects_exactly_what_its_data_presets_collect():
    from lpdt.config import make_config, to_dict

    root = Path(__file__).resolve().parents[1]
    s = sw.load_sweep(root / "configs" / "sweeps" / "cheetah_cpu.yaml")
    assert len(s.cells) == 2 * 3 * 2 * 4 and s.cells[0].config.family == "cheetah_dir"
    for fam in ("cheetah_dir", "cheetah_vel"):
        preset = make_config(root / "configs" / "cpu" / f"{fam}_data.yaml")
        for cell in (c for c in s.cells if c.config.family == fam):
            assert to_dict(cell.config.collect) == to_dict(preset.collect), fam
            assert cell.config.data_dir == preset.data_dir
    lpdt = next(c for c in s.cells if c.method == "lpdt-classifier").config.model.backbone
    ctrl = next(c for c in s.cells if c.method == "random-init").config.model.backbone
    assert (lpdt.n_layers_keep, lpdt.finetune, lpdt.init) == (ctrl.n_layers_keep, "lora", "pretrained")
    assert (ctrl.finetune, ctrl.init) == ("full", "random")


def test_cheetah_infonce_arm_equals_the_study_but_for_its_regulariser():
    """configs/sweeps/cheetah_cpu_infonce.yaml's cells are the study's LPDT cells (both families, both
    ratios, 3 seeds) with ``model.reg=infonce``, and land in the same runs folder, so they can be reported
    beside them."""
    from lpdt.config import to_dict

    root = Path(__file__).resolve().parents[1]
    arm = sw.load_sweep(root / "configs" / "sweeps" / "cheetah_cpu_infonce.yaml").cells
    study = [c for c in sw.load_sweep(root / "configs" / "sweeps" / "cheetah_cpu.yaml").cells
             if c.method == "lpdt-classifier"]
    assert len(arm) == len(study) == 12 and {c.method for c in arm} == {"lpdt-infonce"}
    for a, b in zip(arm, study, strict=True):
        assert a.run_dir.parent == b.run_dir.parent
        assert sw._differences(to_dict(a.config), to_dict(b.config)) == [
            "method: 'lpdt-infonce' -> 'lpdt-classifier'", "model.reg: 'infonce' -> 'classifier'",
            f"name: {a.config.name!r} -> {b.config.name!r}"]


def test_committed_cheetah_study_counts_as_done(tmp_path, monkeypatch):
    """Every cell of the study has its small files under results/cheetah-cpu/, and the sweep takes each
    as done: a clone can regenerate the report and extend the study without retraining a cell.

    If this fails after a change of a default, the committed cells no longer match what the sweep file
    would train: keep the old behaviour as the default, or rerun the study.
    """
    s = sw.load_sweep(ROOT / "configs" / "sweeps" / "cheetah_cpu.yaml")
    monkeypatch.chdir(tmp_path)  # the cells' runs_dir is relative: runs/cheetah-cpu here
    assert _restore_committed(s.cells) == len(s.cells)
    assert [sw.cell_state(c) for c in s.cells] == ["done"] * len(s.cells) == ["done"] * 48


def test_committed_infonce_arm_cells_count_as_done(tmp_path, monkeypatch):
    """The InfoNCE arm's 9 committed cells are done and its 3 unrun ones (Cheetah-vel, ratio 0.1) new, so
    a clone finishes the arm without retraining what ran (docs/results.md reports those 9)."""
    s = sw.load_sweep(ROOT / "configs" / "sweeps" / "cheetah_cpu_infonce.yaml")
    monkeypatch.chdir(tmp_path)
    assert _restore_committed(s.cells) == 9
    new = [c for c in s.cells if sw.cell_state(c) == "new"]
    assert len(new) == 3 and {(c.config.family, c.config.train.ratio) for c in new} == {("cheetah_vel", 0.1)}
    assert sum(sw.cell_state(c) == "done" for c in s.cells) == 9


ROOT = Path(__file__).resolve().parents[1]


def _restore_committed(cells) -> int:
    """Copy each cell's committed config and eval file from results/cheetah-cpu/ into its run folder (as
    ``benchmarks/cheetah_study.sh`` does); returns how many cells had them."""
    import shutil

    n = 0
    for c in cells:
        src = ROOT / "results" / "cheetah-cpu" / c.run_dir.name
        if not (src / "config.yaml").is_file():
            continue
        assert (src / "eval" / "last.json").is_file(), c.run_dir.name
        (c.run_dir / "eval").mkdir(parents=True)
        shutil.copy(src / "config.yaml", c.run_dir / "config.yaml")
        shutil.copy(src / "eval" / "last.json", c.run_dir / "eval" / "last.json")
        n += 1
    return n


@pytest.mark.slow
def test_collect_and_sweep_on_a_real_local_ray_cluster(tmp_path):
    """No stubs: collection (collect.executor=ray) writes real datasets, a Ray sweep trains and evaluates on them."""
    pytest.importorskip("ray")
    data = tmp_path / "data"
    collect = ["family=point_robot", f"data_dir={data}", "collect.executor=ray", "collect.workers=2",
               "collect.sac_steps=40", "collect.checkpoint_every=20", "collect.learning_starts=20",
               "collect.batch_size=16", "collect.hidden=16", "collect.episodes=2", "collect.prompt_episodes=2",
               "collect.checkpoint_eval_episodes=1", "collect.qualities=[expert]"]
    assert main(["collect", *collect]) == 0
    manifest = json.loads((data / "point_robot" / "manifest.json").read_text())
    assert len(manifest["family"]["task_params"]) == 50
    path = write_sweep(tmp_path, overrides=[f"runs_dir={tmp_path}/runs", f"data_dir={data}", *TINY],
                       grid={"method": ["prompt-dt"], "train.seed": [0, 1]}, sweep={"executor": "ray"})
    assert main(["sweep", "-c", str(path)]) == 0
    for c in sw.load_sweep(path).cells:
        assert sw.cell_state(c) == "done"
        res = json.loads((c.run_dir / "eval" / "last.json").read_text())
        assert res["tasks"] == [45, 46, 47, 48, 49] and res["train_seed"] == c.config.train.seed


def test_round_two_cells_differ_from_the_committed_study_only_where_round_two_changed():
    """configs/sweeps/cheetah_cpu_r2.yaml re-runs the study's Prompt-DT and LPDT cells ("after"); each cell
    equals its committed "before" cell (cheetah_cpu.yaml, or its InfoNCE arm) but for round two's keys."""
    from lpdt.config import to_dict

    sweeps = ROOT / "configs" / "sweeps"
    after = sw.load_sweep(sweeps / "cheetah_cpu_r2.yaml").cells
    before = {(c.method, c.config.family, c.config.train.ratio, c.config.train.seed): c
              for f in ("cheetah_cpu.yaml", "cheetah_cpu_infonce.yaml") for c in sw.load_sweep(sweeps / f).cells}
    assert len(after) == 36 and {c.method for c in after} == {"prompt-dt", "lpdt-classifier", "lpdt-infonce"}
    allowed = {"name", "runs_dir", "model.reg_hidden", "model.reg_arch", "model.infonce_temperature",
               "model.infonce_pairs", "model.prompt_rtg", "model.prompt_window"}
    for a in after:
        b = before[(a.method, a.config.family, a.config.train.ratio, a.config.train.seed)]
        keys = {d.split(":")[0] for d in sw._differences(to_dict(a.config), to_dict(b.config))}
        assert keys <= allowed, (a.run_dir.name, keys - allowed)
        assert {"model.reg_arch", "model.prompt_rtg"} <= keys
        assert a.run_dir.parent.name == "cheetah-cpu-r2" and b.run_dir.parent.name == "cheetah-cpu"
