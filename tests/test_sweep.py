"""lpdt sweep: the grid, precedence of overrides, resume / skip / refuse, and a real Ray run."""

from __future__ import annotations

import json
import math
import re
import shutil
from functools import partial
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


def test_cell_threads_follow_sweep_threads_then_omp_num_threads_then_the_cores_per_cell(tmp_path, monkeypatch):
    """Two one-thread sweeps side by side on 2 cores: a pool whose last cell runs alone must not take both
    cores (it did: cpu_count // 1 overrode OMP_NUM_THREADS=1 and the two cells ran 4 threads on 2 cores)."""
    import os

    monkeypatch.setattr(os, "cpu_count", lambda: 8)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    opts = sw.SweepOptions
    assert sw.cell_threads(opts(executor="process", workers=2), 2) == 4  # the cores shared among the cells
    assert sw.cell_threads(opts(executor="process", workers=2), 1) == 8  # one cell left: all of them
    assert sw.cell_threads(opts(executor="ray"), 1) == 1 and sw.cell_threads(opts(executor="serial"), 1) is None
    monkeypatch.setenv("OMP_NUM_THREADS", "1")
    assert sw.cell_threads(opts(executor="process", workers=2), 1) == 1  # the user's setting wins
    assert sw.cell_threads(opts(executor="serial"), 1) == 1 and sw.cell_threads(opts(executor="ray"), 1) == 1
    assert sw.cell_threads(opts(executor="process", workers=2, threads=3), 1) == 3  # sweep.threads over both
    monkeypatch.setenv("OMP_NUM_THREADS", "junk")
    assert sw.cell_threads(opts(executor="process", workers=2), 2) == 4
    s = sw.load_sweep(write_sweep(tmp_path), ["sweep.threads=2"])
    assert s.options.threads == 2
    for bad in ("sweep.threads=-1", "sweep.threads=1.5"):
        with pytest.raises(ConfigError, match="sweep.threads"):
            sw.load_sweep(write_sweep(tmp_path), [bad])


def test_a_serial_sweep_sets_the_threads_it_is_given_and_the_pool_passes_them_to_its_workers(tmp_path,
                                                                                            monkeypatch):
    import torch

    seen: dict[str, object] = {}
    monkeypatch.setattr(sw, "run_jobs", lambda fn, jobs, ex, w, on_result=None, initializer=None, **k:
                        seen.update(initializer=initializer, threads=torch.get_num_threads()))
    monkeypatch.setattr(sw, "cell_state", lambda c: "new")
    before = torch.get_num_threads()
    try:
        sw.run_sweep(sw.load_sweep(write_sweep(tmp_path), ["sweep.threads=1"]), progress=False)
        assert seen["threads"] == 1 and seen["initializer"] is None  # serial: set in this process
        torch.set_num_threads(before)
        sw.run_sweep(sw.load_sweep(write_sweep(tmp_path), ["sweep.executor=process", "sweep.workers=2",
                                                           "sweep.threads=3"]), progress=False)
        assert seen["threads"] == before and seen["initializer"].args == (3,)  # the workers set it, not this one
    finally:
        torch.set_num_threads(before)


def test_precedence_when_the_layers_set_the_same_key(tmp_path):
    """overrides < family_overrides < the method's overrides < the grid < the command line, key by key."""
    spec = write_sweep(
        tmp_path,
        overrides=[f"runs_dir={tmp_path}/runs", *TINY, "train.lr=0.001", "train.warmup_steps=1",
                   "model.reg_weight=0.3"],
        family_overrides={"point_robot": ["train.lr=0.002", "train.warmup_steps=2"]},
        methods={"wide": ["model.backbone.kind=scratch", "model.backbone.hidden=36", "model.reg=classifier",
                          "train.warmup_steps=3"]},
        grid={"method": ["prompt-dt", "wide"], "model.backbone.hidden": [48], "train.batch_per_task": [2]},
    )
    s = sw.load_sweep(spec, ["train.batch_per_task=3"])
    by = {c.method: c.config for c in s.cells}
    assert set(by) == {"prompt-dt", "wide"}
    assert {c.train.lr for c in by.values()} == {0.002}  # the family's override beats the common one
    assert by["prompt-dt"].train.warmup_steps == 2  # ... and stands where the method says nothing
    assert by["wide"].train.warmup_steps == 3  # the method beats the family
    assert by["wide"].model.backbone.hidden == 48 == by["prompt-dt"].model.backbone.hidden  # the grid beats the method
    assert {c.train.batch_per_task for c in by.values()} == {3}  # the command line beats the grid
    assert by["wide"].model.reg_weight == 0.3 and by["wide"].model.reg == "classifier"  # unset above: kept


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
    # a cell whose saved config differs is refused, naming the key (a shorter budget than it trained: another run)
    with pytest.raises(ConfigError, match="train.steps: 4 -> 2"):
        sw.run_sweep(sw.load_sweep(path, ["train.steps=2"]))
    # a key the saved config lacks (an option newer than the run) counts as its default: still done,
    # but refused where the cell sets it to something else
    saved_path = cells[1].run_dir / "config.yaml"
    saved = yaml.safe_load(saved_path.read_text())
    del saved["collect"]["rollout_noise"]
    saved_path.write_text(yaml.safe_dump(saved))
    assert sw.cell_state(sw.load_sweep(path).cells[1]) == "done"
    with pytest.raises(ConfigError, match="collect.rollout_noise: 1.0 -> 0.25"):
        sw.cell_state(sw.load_sweep(path, ["collect.rollout_noise=0.25"]).cells[1])


def test_a_longer_budget_trains_a_finished_cell_on_and_evaluates_it_again(tmp_path, fake_data, monkeypatch):
    """train.steps is not in a run's name: a sweep that asks a finished cell for more steps (and another logging
    and evaluation cadence, which a resume may change) finds it ``stopped``, trains it on from its last
    checkpoint — the steps before kept, not retrained — and replaces its evaluation with one of the new last step;
    eval.steps evaluates the earlier checkpoint. The saved config then says the new budget, and the cell is done."""
    import lpdt.eval.evaluate as ev
    import lpdt.train.loop as loop

    monkeypatch.setattr(ev, "load_prompts", fake_data.load_prompts)
    path = write_sweep(tmp_path, grid={"method": ["prompt-dt"], "train.seed": [0]})
    sw.run_sweep(sw.load_sweep(path))
    [cell] = sw.load_sweep(path).cells
    run = cell.run_dir
    assert json.loads((run / "eval" / "last.json").read_text())["step"] == 4
    first = [r for r in loop.read_metrics(run / "metrics.jsonl") if "loss" in r]
    longer = ["train.steps=8", "train.log_every=2", "train.ckpt_every=4", "eval.steps=[4]"]
    [cell] = sw.load_sweep(path, longer).cells
    assert cell.run_dir == run and sw.cell_state(cell) == "stopped"
    [out] = sw.run_sweep(sw.load_sweep(path, longer))
    assert out["state"] == "ran" and out["resumed_from"] == 4
    recs = [r for r in loop.read_metrics(run / "metrics.jsonl") if "loss" in r]
    assert recs[: len(first)] == first  # the first budget's steps, as they were
    assert [r["step"] for r in recs[len(first):]] == [6, 8]  # then the new cadence
    assert json.loads((run / "eval" / "last.json").read_text())["step"] == 8
    assert json.loads((run / "eval" / "4.json").read_text())["step"] == 4
    assert yaml.safe_load((run / "config.yaml").read_text())["train"]["steps"] == 8
    assert sw.cell_state(sw.load_sweep(path, longer).cells[0]) == "done"
    with pytest.raises(ConfigError, match="train.steps: 8 -> 4"):  # and the shorter budget is now another run
        sw.cell_state(sw.load_sweep(path).cells[0])
    # a continuation stopped after the resume wrote the longer budget, before the new evaluation: not done, and the
    # report says so (without checkpoints too, as under results/); the sweep evaluates it again
    earlier = {**json.loads((run / "eval" / "4.json").read_text()), "checkpoint": "last"}  # last.json at step 4
    (run / "eval" / "last.json").write_text(json.dumps(earlier))
    assert sw.cell_state(sw.load_sweep(path, longer).cells[0]) == "stopped"
    from lpdt.report.load import load_run

    shutil.copytree(run, tmp_path / "copy", ignore=shutil.ignore_patterns("checkpoints"))
    _, notes = load_run(tmp_path / "copy")
    assert any("evaluates step 4 of the run's train.steps 8" in n for n in notes)
    [out] = sw.run_sweep(sw.load_sweep(path, longer))
    assert out["state"] == "ran" and json.loads((run / "eval" / "last.json").read_text())["step"] == 8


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


def test_a_method_with_its_own_preset_per_family(tmp_path):
    """methods.NAME: {preset: FILE, overrides: [...]}: that method's cells start from FILE ({family} = the cell's
    family) in place of the sweep's base; the other methods keep the base; the precedence after it is unchanged;
    a known method keeps its overrides; a malformed entry or a missing preset is one clear error."""
    for fam, steps in (("point_robot", 7), ("cheetah_vel", 9)):
        (tmp_path / f"{fam}_special.yaml").write_text(yaml.safe_dump(
            {"family": fam, "train": {"steps": steps, "lr": 0.5}, "model": {"context_len": 3}}))
    (tmp_path / "base.yaml").write_text(yaml.safe_dump({"train": {"lr": 0.25}}))
    path = write_sweep(tmp_path, base="base.yaml",
                       methods={"special": {"preset": "{family}_special.yaml", "overrides": ["model.reg=classifier"]}},
                       grid={"method": ["prompt-dt", "special"], "family": ["point_robot", "cheetah_vel"]})
    s = sw.load_sweep(path)
    by = {(c.method, c.config.family): c.config for c in s.cells}
    # the sweep's overrides come after the preset (train.steps=4 from TINY), the preset's other keys stay
    assert by[("special", "point_robot")].train.lr == 0.5 and by[("special", "cheetah_vel")].train.lr == 0.5
    assert by[("special", "cheetah_vel")].model.context_len == 4  # TINY's override wins over the preset's 3
    assert by[("special", "point_robot")].model.reg == "classifier"
    assert by[("prompt-dt", "point_robot")].train.lr == 0.25 and by[("prompt-dt", "cheetah_vel")].model.reg == "none"
    no_tiny = write_sweep(tmp_path, base="base.yaml", overrides=[f"runs_dir={tmp_path}/runs"],
                          methods={"special": {"preset": "{family}_special.yaml"}},
                          grid={"method": ["special"], "family": ["point_robot", "cheetah_vel"]})
    assert [c.config.train.steps for c in sw.load_sweep(no_tiny).cells] == [7, 9]
    # a known method's name keeps its own overrides (lpdt.methods), the entry's come after them
    known = write_sweep(tmp_path, base="base.yaml", methods={"prompt-rein": {"preset": "{family}_special.yaml",
                                                                             "overrides": ["model.reg=classifier"]}},
                        grid={"method": ["prompt-rein"], "family": ["point_robot"]})
    (cell,) = sw.load_sweep(known).cells
    assert (cell.config.model.variant, cell.config.model.reg, cell.config.train.lr) == ("reinformer", "classifier", 0.5)
    for bad, msg in (({"preset": "{family}_special.yaml", "extra": 1}, "list of overrides or"),
                     ({"overrides": ["model.reg=none"]}, "list of overrides or"),
                     ({"preset": "{family}_missing.yaml"}, "not found")):
        path = write_sweep(tmp_path, methods={"special": bad}, grid={"method": ["special"]})
        with pytest.raises(ConfigError, match=msg):
            sw.load_sweep(path)


def test_table1_paper_runs_each_baseline_at_its_own_paper_preset():
    """configs/sweeps/table1_paper.yaml: the seven methods (and LPDT-Rein) on the five families; Meta-DT, CORRO
    and CSRO at configs/paper/<family>_{metadt,corro,csro}.yaml, whose values differ per family."""
    from lpdt.config import make_config

    t = sw.load_sweep(ROOT / "configs" / "sweeps" / "table1_paper.yaml")
    fams = ["point_robot", "cheetah_vel", "cheetah_dir", "ant_dir", "reach"]
    assert set(t.families) == set(fams)
    want = {"prompt-dt", "prompt-rein", "corro", "csro", "meta-dt", "lpdt-classifier", "lpdt-infonce", "lpdt-rein"}
    for fam in fams:
        mine = [c for c in t.cells if c.config.family == fam]
        assert {c.method for c in mine} == want and len(mine) == 3 * len(want), fam
        for m, variant in (("meta-dt", "metadt"), ("corro", "corro"), ("csro", "csro")):
            cfg = next(c.config for c in mine if c.method == m)
            ref = make_config(ROOT / "configs" / "paper" / f"{fam}_{variant}.yaml")
            assert cfg.model.variant == variant and cfg.train.steps == ref.train.steps, (fam, m)
            assert cfg.train.lr == ref.train.lr and cfg.collect == ref.collect, (fam, m)
            if variant != "metadt":
                assert getattr(cfg.model, variant) == getattr(ref.model, variant), (fam, m)
        assert next(c.config for c in mine if c.method == "meta-dt").eval.target == "dataset_max"
    lr = {c.config.family: c.config.train.lr for c in t.cells if c.method == "meta-dt"}
    assert len(set(lr.values())) > 1  # Meta-DT's learning rate is per family


def test_cli_lists_cells(tmp_path, capsys):
    assert main(["sweep", "-c", str(write_sweep(tmp_path)), "--list"]) == 0
    *lines, total = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 4 and all(ln.startswith("new") and "no estimate" in ln for ln in lines)
    assert total.startswith("0 of 4 cells done; 4 left") and "4 without an estimate" in total
    assert main(["sweep", "-c", str(write_sweep(tmp_path)), "--list", "sweep.only=method=wide,train.seed=1"]) == 0
    (line, _) = capsys.readouterr().out.strip().splitlines()
    assert "/wide_point_robot" in line and "_s1  (" in line
    assert main(["sweep", "-c", str(write_sweep(tmp_path)), "--list", "sweep.only=method=wide|prompt-dt"]) == 0
    assert len(capsys.readouterr().out.strip().splitlines()) == 5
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
        tuned = (yaml.safe_load(f.read_text()) or {}).get("tuned")
        if tuned and not (f.parent / tuned).is_file():  # a study at picks not committed yet: says so, names the file
            with pytest.raises(ConfigError, match=f"tuned file {re.escape(repr(tuned))} not found"):
                sw.load_sweep(f)
            continue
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


def test_every_committed_run_is_a_done_cell_of_its_sweep(tmp_path, monkeypatch):
    """Every run committed under results/<name>/ is a cell of a sweep file of that name under configs/sweeps/,
    and that sweep takes it as done: no committed result is left behind by a change of a default (it would
    show as new and be trained again, under a name no table reads). The fix when this fails: pin the old
    behaviour in that sweep file, as configs/sweeps/cheetah_cpu.yaml does, or run the cells again."""
    from collections import defaultdict

    by_name = defaultdict(list)
    for f in sorted((ROOT / "configs" / "sweeps").glob("*.yaml")):
        tuned = (yaml.safe_load(f.read_text()) or {}).get("tuned")
        if tuned and not (f.parent / tuned).is_file():  # a study at picks not committed yet has no committed cell
            assert not (ROOT / "results" / (yaml.safe_load(f.read_text())["name"])).exists(), f
            continue
        s = sw.load_sweep(f)
        by_name[s.name].extend(s.cells)
    results = ROOT / "results"
    # a study is results/<name>/, or results/<group>/<name>/ for cells run again apart from the table (the
    # Prompt-DT controls on another machine's collection, results/intel-data/): both are cells of sweep <name>
    studies = [d for d in sorted([*results.iterdir(), *results.glob("*/*")])
               if d.is_dir() and any(d.glob("*/config.yaml"))]
    assert {"smoke", "cheetah-cpu", "cheetah-cpu-r2", "cheetah-cpu-context"} <= {d.name for d in studies}
    for i, d in enumerate(studies):
        here = tmp_path / str(i)  # one run folder per study: a control shares its cell's name with the table's
        here.mkdir()
        monkeypatch.chdir(here)
        committed = {r.parent.name for r in d.glob("*/config.yaml")}
        cells = {c.run_dir.name: c for c in by_name.get(d.name, [])}
        assert committed <= set(cells), (d.name, sorted(committed - set(cells))[:3])
        mine = [cells[n] for n in sorted(committed)]
        assert _restore_committed(mine, str(d.relative_to(results))) == len(committed)
        assert [sw.cell_state(c) for c in mine] == ["done"] * len(mine), d.name


def _restore_committed(cells, study: str = "cheetah-cpu") -> int:
    """Copy each cell's committed config and eval files (its own and those of ``eval.steps``) from
    results/<study>/ into its run folder (as ``benchmarks/cheetah_study.sh`` does); returns how many cells had them."""
    import shutil

    n = 0
    for c in cells:
        src = ROOT / "results" / study / c.run_dir.name
        if not (src / "config.yaml").is_file():
            continue
        assert (src / "eval" / "last.json").is_file(), c.run_dir.name
        (c.run_dir / "eval").mkdir(parents=True)
        shutil.copy(src / "config.yaml", c.run_dir / "config.yaml")
        for ev in (src / "eval").glob("*.json"):
            shutil.copy(ev, c.run_dir / "eval" / ev.name)
        n += 1
    return n


#: a collection of every point_robot task in seconds: one SAC checkpoint per task, expert data only
TINY_COLLECT = ["collect.executor=serial", "collect.sac_steps=20", "collect.checkpoint_every=20",
                "collect.learning_starts=10", "collect.batch_size=16", "collect.hidden=16", "collect.episodes=2",
                "collect.prompt_episodes=2", "collect.checkpoint_eval_episodes=1", "collect.qualities=[expert]",
                "collect.references=false"]


@pytest.mark.slow
def test_sweep_with_collect_true_collects_the_data_its_cells_train_on(tmp_path):
    """collect: true: before the cells, the family's datasets are written with the cells' collect settings;
    the cells then train and evaluate on them (no stubs)."""
    from lpdt.data import storage as st

    data = tmp_path / "data"
    path = write_sweep(tmp_path, overrides=[*corro_cells(tmp_path), f"data_dir={data}", *TINY_COLLECT],
                       grid={"method": ["corro"], "train.seed": [0]}, collect=True)
    assert not data.exists()
    out = sw.run_sweep(sw.load_sweep(path), progress=False)
    manifest = st.read_manifest(data, "point_robot")
    assert len(manifest["datasets"]) == 50 * 2 and manifest["sac_steps"] == 20  # expert + prompt of every task
    assert manifest["collect"]["episodes"] == 2 and manifest["collect"]["qualities"] == ["expert"]
    assert [o["state"] for o in out] == ["ran"]
    (cell,) = sw.load_sweep(path).cells
    assert sw.cell_state(cell) == "done"
    assert json.loads((cell.run_dir / "eval" / "last.json").read_text())["tasks"] == [45, 46, 47, 48, 49]


_INITIALIZED: list[bool] = []
"""In a worker: set when the executor ran the sweep's initializer there (:func:`initializer_marking`)."""


def initializer_marking(inner):
    """The sweep's worker initializer ``inner``, then a mark that it ran in this process."""
    inner()
    _INITIALIZED.append(True)


def run_cell_on_fake_data(config, progress=None):
    """:func:`lpdt.sweep.run_cell` in the worker it runs in, on tests/conftest.py's Point-robot-shaped episodes
    (so pool and Ray workers need no collection). Its summary gains the worker's process id and whether the
    sweep's initializer ran in that worker. Module level: the workers import it."""
    import os

    import lpdt.eval.evaluate as ev
    import lpdt.train.loop as loop
    from tests.conftest import point_episodes

    eps, prompts = point_episodes(range(50)), point_episodes(range(50), n_eps=2, seed=9)
    fake = {"load_episodes": lambda d, f, q, ts, r=1.0: {int(t): eps[int(t)] for t in ts},
            "load_prompts": lambda d, f, ts: {int(t): prompts[int(t)] for t in ts},
            "check_task_params": lambda *a, **k: None}
    targets = [(loop, "load_episodes"), (loop, "load_prompts"), (loop, "check_task_params"), (ev, "load_prompts"),
               (ev, "check_task_params")]
    saved = [getattr(m, k) for m, k in targets]
    for m, k in targets:
        setattr(m, k, fake[k])
    try:
        return {**sw.run_cell(config, progress), "pid": os.getpid(), "initialized": bool(_INITIALIZED)}
    finally:  # Ray reuses its workers: leave them as they were
        for (m, k), f in zip(targets, saved, strict=True):
            setattr(m, k, f)
        _INITIALIZED.clear()


def corro_cells(tmp_path):
    """Tiny CORRO cells: a worker trains one without importing transformers (seconds, not tens of seconds)."""
    from tests.learners.test_context_learners import TINY as CONTEXT_TINY

    return [f"runs_dir={tmp_path}/runs", "train.steps=4", "train.log_every=2", "train.ckpt_every=2", "eval.episodes=1",
            "eval.seeds=[0]", *CONTEXT_TINY["corro"]]


def _cells_on_fake_data(monkeypatch):
    """run_sweep's cells run as :func:`run_cell_on_fake_data`, its initializer as :func:`initializer_marking`
    (only the job and the initializer are wrapped; the executor is the real one)."""
    real = sw.run_jobs

    def spy(fn, jobs, *a, initializer=None, **k):
        assert fn is sw.run_cell and initializer is not None
        return real(run_cell_on_fake_data, jobs, *a, initializer=partial(initializer_marking, initializer), **k)

    monkeypatch.setattr(sw, "run_jobs", spy)


@pytest.mark.slow
def test_sweep_runs_its_cells_in_a_process_pool_with_a_share_of_the_cores_each(tmp_path, monkeypatch):
    """sweep.executor=process: two cells in two pool workers (not this process), each with its share of the
    cores as torch threads (6 cores / 2 workers = 3)."""
    import os

    _cells_on_fake_data(monkeypatch)
    monkeypatch.setattr(os, "cpu_count", lambda: 6)
    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)  # (set, it would be each cell's threads)
    path = write_sweep(tmp_path, overrides=corro_cells(tmp_path),
                       grid={"method": ["corro"], "train.seed": [0, 1]},
                       sweep={"executor": "process", "workers": 2})
    out = sw.run_sweep(sw.load_sweep(path), progress=False)
    assert [o["state"] for o in out] == ["ran", "ran"]
    assert [o["threads"] for o in out] == [3, 3], "the pool workers did not get their share of the cores"
    assert all(o["initialized"] and math.isfinite(o["mean"]) for o in out)
    pids = [o["pid"] for o in out]
    assert os.getpid() not in pids and len(set(pids)) == 2, f"cells ran in {pids}, this process is {os.getpid()}"
    for c in sw.load_sweep(path).cells:
        assert sw.cell_state(c) == "done"
        assert json.loads((c.run_dir / "eval" / "last.json").read_text())["train_seed"] == c.config.train.seed


@pytest.mark.slow
def test_ray_spreads_a_sweeps_cells_over_its_workers(tmp_path, monkeypatch):
    """sweep.executor=ray: each cell is one Ray task of one CPU (ray_num_cpus), so the two cells run in two
    workers, neither of them this process, each set up by the initializer with one torch thread."""
    pytest.importorskip("ray")
    import os

    _cells_on_fake_data(monkeypatch)
    monkeypatch.setattr(os, "cpu_count", lambda: 6)  # a pool's share would be 3 threads: a Ray cell takes 1
    path = write_sweep(tmp_path, overrides=corro_cells(tmp_path),
                       grid={"method": ["corro"], "train.seed": [0, 1]},
                       sweep={"executor": "ray", "workers": 2})
    out = sw.run_sweep(sw.load_sweep(path), progress=False)
    assert [o["state"] for o in out] == ["ran", "ran"] and [o["threads"] for o in out] == [1, 1]
    assert all(o["initialized"] and math.isfinite(o["mean"]) for o in out)
    pids = [o["pid"] for o in out]
    assert os.getpid() not in pids and len(set(pids)) == 2, f"cells ran in {pids}, this process is {os.getpid()}"
    assert all(sw.cell_state(c) == "done" for c in sw.load_sweep(path).cells)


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
    """configs/sweeps/cheetah_cpu_r2.yaml re-runs the study's Prompt-DT, LPDT and Meta-DT cells ("after"); each
    cell equals its committed "before" cell (cheetah_cpu.yaml, or its InfoNCE arm) but for round two's keys
    (Meta-DT: also its evaluation target, each test task's best offline return)."""
    from lpdt.config import to_dict

    sweeps = ROOT / "configs" / "sweeps"
    after = sw.load_sweep(sweeps / "cheetah_cpu_r2.yaml").cells
    before = {(c.method, c.config.family, c.config.train.ratio, c.config.train.seed): c
              for f in ("cheetah_cpu.yaml", "cheetah_cpu_infonce.yaml") for c in sw.load_sweep(sweeps / f).cells}
    assert len(after) == 48
    assert {c.method for c in after} == {"prompt-dt", "lpdt-classifier", "lpdt-infonce", "meta-dt"}
    allowed = {"name", "runs_dir", "model.reg_hidden", "model.reg_arch", "model.infonce_temperature",
               "model.infonce_pairs", "model.prompt_rtg", "model.prompt_window"}
    for a in after:
        b = before[(a.method, a.config.family, a.config.train.ratio, a.config.train.seed)]
        keys = {d.split(":")[0] for d in sw._differences(to_dict(a.config), to_dict(b.config))}
        mine = allowed | ({"eval.target"} if a.method == "meta-dt" else set())
        assert keys <= mine, (a.run_dir.name, keys - mine)
        assert {"model.reg_arch", "model.prompt_rtg"} <= keys
        if a.method == "meta-dt":
            assert a.config.eval.target == "dataset_max" and b.config.eval.target in (None, 700.0)
        assert a.run_dir.parent.name == "cheetah-cpu-r2" and b.run_dir.parent.name == "cheetah-cpu"


def _fake_done(cell) -> None:
    """A cell's run folder as a finished run leaves it: its config and an eval file."""
    from lpdt.config import to_dict
    from lpdt.learners import get_learner

    (cell.run_dir / "eval").mkdir(parents=True)
    (cell.run_dir / "config.yaml").write_text(yaml.safe_dump(to_dict(get_learner(cell.config).resolve(cell.config))))
    (cell.run_dir / "eval" / "last.json").write_text(json.dumps({"run": cell.config.name}))


def test_moved_runs_and_data_folders_keep_the_cells(tmp_path, capsys):
    """Where data and runs live is not what a cell is: data_dir=/runs_dir= on the command line rename no cell,
    and a finished cell stays done after its folder moved."""
    import shutil

    path = write_sweep(tmp_path)
    cells = sw.load_sweep(path).cells
    for c in cells:
        _fake_done(c)
    shutil.move(tmp_path / "runs", tmp_path / "moved")
    moved = sw.load_sweep(path, [f"runs_dir={tmp_path}/moved", f"data_dir={tmp_path}/data2"]).cells
    assert [c.config.name for c in moved] == [c.config.name for c in cells]
    assert all(c.run_dir == tmp_path / "moved" / "t" / c.config.name for c in moved)
    assert [sw.cell_state(c) for c in moved] == ["done"] * 4
    # a cell of another config is marked by --list (which lists the others), not an abort
    cfg = yaml.safe_load((moved[0].run_dir / "config.yaml").read_text())
    cfg["train"]["lr"] = 0.5
    (moved[0].run_dir / "config.yaml").write_text(yaml.safe_dump(cfg))
    (moved[1].run_dir / "eval" / "last.json").write_text('{"run": "x", "me')  # torn
    assert main(["sweep", "-c", str(path), "--list", f"runs_dir={tmp_path}/moved"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"mismatch {moved[0].run_dir}") and "train.lr: 0.5 -> 0.0001" in out[1]
    assert out[2].startswith(f"damaged  {moved[1].run_dir}") and "last.json is damaged" in out[3]
    assert [ln.split()[0] for ln in out[4:-1]] == ["done", "done"]
    assert out[-1].startswith("2 of 4 cells done; 2 left")
    # running it refuses with one line naming the file and the fix
    assert main(["sweep", "-c", str(path), f"runs_dir={tmp_path}/moved", "sweep.only=train.seed=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "last.json is damaged" in err[0] and "delete it and re-run the sweep" in err[0]
    # a stopped cell whose checkpoint pointer is torn is marked before anything runs
    (moved[2].run_dir / "eval" / "last.json").unlink()
    (moved[2].run_dir / "checkpoints").mkdir()
    (moved[2].run_dir / "checkpoints" / "last.json").write_text('{"step": 4, "pa')
    state, why = sw.cell_status(moved[2])
    assert state == "damaged" and "checkpoints/last.json is damaged" in why


def test_only_matching_no_cell_says_so(tmp_path):
    path = write_sweep(tmp_path)
    with pytest.raises(ConfigError, match=r"method=nope matches no cell; the grid's values of method: prompt-dt\|wide"):
        sw.select_cells(sw.load_sweep(path, ["sweep.only=method=nope"]))
    with pytest.raises(ConfigError, match=r"train.seed=2 matches no cell; .*train.seed: 0\|1"):
        sw.select_cells(sw.load_sweep(path, ["sweep.only=method=wide,train.seed=1|2"]))
    assert len(sw.select_cells(sw.load_sweep(path, ["sweep.only=method=wide,train.seed=1"]))) == 1


def test_list_estimates_what_the_cells_left_cost_from_the_finished_ones(tmp_path, capsys):
    """--list: a cell left costs its method's finished cells' seconds per sequence-step x its batch x its steps,
    plus their evaluation's seconds per env step x its own, plus their stages' seconds."""
    path = write_sweep(tmp_path, grid={"method": ["prompt-dt", "wide"], "train.seed": [0, 1],
                                       "train.batch_per_task": [1, 2]})
    cells = sw.select_cells(sw.load_sweep(path))
    done = next(c for c in cells if c.method == "prompt-dt" and c.config.train.seed == 0
                and c.config.train.batch_per_task == 1)
    _fake_done(done)
    # 4 steps in two windows: 2 steps at 1 step/s, 2 at 0.5 step/s -> 6 s, 1.5 s a step; a 10 s stage;
    # evaluation: rollouts of 3 s + 5 s
    recs = [{"step": 2, "loss": 1.0, "steps_per_s": 1.0}, {"step": 4, "loss": 1.0, "steps_per_s": 0.5},
            {"step": 0, "stage": "cvae", "stage_step": 2, "stage_train_s": 10.0}]
    (done.run_dir / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    (done.run_dir / "eval" / "last.json").write_text(json.dumps({"timing": {"rollout_s": [3.0, 5.0]}}))
    assert sw.measured_seconds(done.run_dir) == (1.5, 10.0, 8.0, 4)
    states = {c.run_dir: sw.cell_state(c) for c in cells}
    costs = sw.estimate_costs(cells, states)
    batch, env_steps = sw._sizes(done.config)
    per_seq, per_env = 1.5 / batch, 8.0 / env_steps
    for c in cells:
        if c is done:
            assert c.run_dir not in costs
            continue
        est = costs[c.run_dir]
        if c.method == "wide":
            assert est is None  # no finished cell of its method
            continue
        b, e = sw._sizes(c.config)
        assert est[0] == pytest.approx(per_seq * b * 4 + 10.0 + per_env * e)
        assert "1 finished prompt-dt cell(s) on point_robot" in est[1]
    twice = next(c for c in cells if c.method == "prompt-dt" and c.config.train.batch_per_task == 2)
    assert costs[twice.run_dir][0] == pytest.approx(2 * 1.5 * 4 + 10.0 + 8.0)  # twice the batch, twice the step
    assert main(["sweep", "-c", str(path), "--list"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert out[-1].startswith("1 of 8 cells done; 7 left, estimated") and "3 of them" in out[-1]
    assert "4 without an estimate" in out[-1]


def test_list_estimates_a_method_with_no_finished_cell_from_its_backbone(tmp_path):
    """Prompt-Rein with no finished cell is estimated from Prompt-DT's on the same backbone (said so); a method on
    another backbone (wider) and Meta-DT (a world-model stage) are not."""
    path = write_sweep(tmp_path, methods={
        "wide": ["model.backbone.kind=scratch", "model.backbone.hidden=36", "model.reg=classifier"],
        "rein": ["model.backbone.kind=scratch", "model.variant=reinformer", "model.reg=none"]},
        grid={"method": ["prompt-dt", "wide", "rein", "meta-dt"], "train.seed": [0]})
    cells = sw.select_cells(sw.load_sweep(path))
    done = next(c for c in cells if c.method == "prompt-dt")
    _fake_done(done)
    (done.run_dir / "metrics.jsonl").write_text(json.dumps({"step": 4, "loss": 1.0, "steps_per_s": 2.0}) + "\n")
    costs = sw.estimate_costs(cells, {c.run_dir: sw.cell_state(c) for c in cells})
    by = {c.method: costs.get(c.run_dir) for c in cells if c is not done}
    assert by["wide"] is None and by["meta-dt"] is None
    assert by["rein"][0] == pytest.approx(0.5 * 4) and "same backbone (prompt-dt on point_robot)" in by["rein"][1]


def test_list_estimates_from_finished_runs_beside_the_sweeps_cells(tmp_path, capsys):
    """A sweep with no finished cell of its own is estimated from the finished runs in its study folder (another
    sweep file of the same name, e.g. one family of a study): a run there whose method matches counts, moved
    folders included; an unfinished or unreadable one does not."""
    path = write_sweep(tmp_path, grid={"method": ["prompt-dt"], "train.seed": [0, 1]})
    first = sw.load_sweep(path).cells
    _fake_done(first[0])
    (first[0].run_dir / "metrics.jsonl").write_text(json.dumps({"step": 4, "loss": 1.0, "steps_per_s": 2.0}) + "\n")
    first[1].run_dir.mkdir(parents=True)  # stopped, no eval: not a basis
    (first[1].run_dir / "config.yaml").write_text("{}")
    (first[0].run_dir.parent / "junk").mkdir()
    (first[0].run_dir.parent / "junk" / "eval").mkdir()
    (first[0].run_dir.parent / "junk" / "eval" / "last.json").write_text("{}")  # no config: passed over
    (tmp_path / "later").mkdir()
    later = write_sweep(tmp_path / "later", grid={"method": ["prompt-dt"], "train.seed": [2]},
                        overrides=[f"runs_dir={tmp_path}/runs", *TINY])
    cells = sw.load_sweep(later).cells
    states = {c.run_dir: sw.cell_state(c) for c in cells}
    assert sw.estimate_costs(cells, states) == {cells[0].run_dir: None}
    near = sw.neighbour_runs(cells)
    assert [c.run_dir for c in near] == [first[0].run_dir] and near[0].method == "prompt-dt"
    est = sw.estimate_costs(cells, states, near)[cells[0].run_dir]
    assert est[0] == pytest.approx(0.5 * 4) and "1 finished prompt-dt cell(s) on point_robot" in est[1]
    assert main(["sweep", "-c", str(later), "--list"]) == 0
    assert "0 of 1 cells done; 1 left, estimated 0.0 process-hours for 1 of them" in capsys.readouterr().out


def test_list_estimates_from_another_studys_runs_of_the_same_method_family_and_backbone(tmp_path):
    """Another study folder beside the sweep's (round one beside round two) lends its finished runs of the cell's
    method, family and backbone, before the method's cells on other families; not a run on another backbone, and
    nothing to a learner without a cost key (Meta-DT), which another study may have run at another size."""
    import shutil

    path = write_sweep(tmp_path, methods={"wide": ["model.backbone.kind=scratch", "model.backbone.hidden=36"]},
                       grid={"method": ["prompt-dt", "wide", "meta-dt"], "train.seed": [0]})
    old = sw.load_sweep(path).cells
    for c in old:
        _fake_done(c)
        (c.run_dir / "metrics.jsonl").write_text(json.dumps({"step": 4, "loss": 1.0, "steps_per_s": 4.0}) + "\n")
    (tmp_path / "runs" / "t").rename(tmp_path / "runs" / "round-one")
    (tmp_path / "new").mkdir()
    new = write_sweep(tmp_path / "new", name="t2", overrides=[f"runs_dir={tmp_path}/runs", *TINY],
                      methods={"wide": ["model.backbone.kind=scratch", "model.backbone.hidden=48"]},
                      grid={"method": ["prompt-dt", "wide", "meta-dt"], "train.seed": [1]})
    cells = sw.load_sweep(new).cells
    states = {c.run_dir: sw.cell_state(c) for c in cells}
    sib = sw.neighbour_runs(cells, siblings=True)
    assert sorted(c.method for c in sib) == ["meta-dt", "prompt-dt", "wide"]
    assert sw.neighbour_runs(cells) == []
    costs = sw.estimate_costs(cells, states, [], sib)
    by = {c.method: costs[c.run_dir] for c in cells}
    assert by["prompt-dt"][0] == pytest.approx(0.25 * 4) and "run(s) on point_robot in round-one" in by["prompt-dt"][1]
    assert by["wide"] is None and by["meta-dt"] is None  # another width; no cost key
    shutil.rmtree(tmp_path / "runs" / "round-one")
    assert sw.neighbour_runs(cells, siblings=True) == []


def test_depth_probe_shares_round_twos_two_layer_cells_and_changes_only_the_depth():
    """configs/sweeps/cheetah_depth_cpu.yaml: its 2-layer cells are round two's LPDT-Classifier cells (same run
    folders, so the committed ones count as done); the 8- and 30-layer cells differ from them in the depth alone,
    the random-init control in its weights and fine-tuning too."""
    from lpdt.config import to_dict

    sweeps = ROOT / "configs" / "sweeps"
    depth = sw.load_sweep(sweeps / "cheetah_depth_cpu.yaml").cells
    r2 = {c.run_dir: c for c in sw.load_sweep(sweeps / "cheetah_cpu_r2.yaml").cells if c.method == "lpdt-classifier"}
    assert len(depth) == 24
    base = {(c.config.train.ratio, c.config.train.seed): c for c in depth if c.method == "lpdt-classifier"}
    assert set(c.run_dir for c in base.values()) <= set(r2)
    for c in base.values():
        assert not sw._differences(to_dict(c.config), to_dict(r2[c.run_dir].config))
    allowed = {"lpdt-classifier-l8": {"model.backbone.n_layers_keep"},
               "lpdt-classifier-l30": {"model.backbone.n_layers_keep"},
               "random-init-l8": {"model.backbone.n_layers_keep", "model.backbone.init", "model.backbone.finetune",
                                  "model.backbone.lora_r", "model.backbone.lora_alpha"}}
    for c in depth:
        if c.method == "lpdt-classifier":
            continue
        ref = base[(c.config.train.ratio, c.config.train.seed)]
        keys = {d.split(":")[0] for d in sw._differences(to_dict(c.config), to_dict(ref.config))} - {"name", "method"}
        assert keys <= allowed[c.method] and "model.backbone.n_layers_keep" in keys, (c.method, keys)
        assert c.config.model.backbone.n_layers_keep == (None if c.method.endswith("l30") else 8)


def _spec(tmp_path: Path, name: str, **over) -> Path:
    """A sweep file ``name``.yaml beside the others in tmp_path (write_sweep's spec under another name)."""
    spec = {"name": name, "overrides": [f"runs_dir={tmp_path}/runs", *TINY],
            "methods": {"wide": ["model.backbone.kind=scratch", "model.backbone.hidden=36", "model.reg=classifier"]},
            "grid": {"method": ["prompt-dt", "wide"], "train.seed": [0, 1]}, "sweep": {"executor": "serial"}}
    spec.update(over)
    path = tmp_path / f"{name}.yaml"
    path.write_text(yaml.safe_dump(spec))
    return path


def test_a_sweep_of_sweeps_takes_each_cell_as_its_own_sweep_makes_it(tmp_path):
    """include: the union's cells are the included sweeps' cells (same names, configs and runs folders), a part
    of one with ``only``, a cell included twice once; sweep.only on the union reads a key that only one
    included grid has from the other cells' configs."""
    a = sw.load_sweep(_spec(tmp_path, "a"))
    b = sw.load_sweep(_spec(tmp_path, "b", grid={"method": ["prompt-dt"], "train.seed": [0, 1, 2],
                                               "train.ratio": [1.0, 0.5]}))
    (tmp_path / "u.yaml").write_text(yaml.safe_dump(
        {"name": "u", "include": ["a.yaml", {"sweep": "b.yaml", "only": "train.ratio=0.5"}, "a.yaml"],
         "sweep": {"executor": "serial", "workers": 3}}))
    u = sw.load_sweep(tmp_path / "u.yaml")
    b_half = [c for c in b.cells if c.config.train.ratio == 0.5]
    assert [c.run_dir for c in u.cells] == [c.run_dir for c in a.cells] + [c.run_dir for c in b_half]
    assert len(u.cells) == 4 + 3 and u.options.workers == 3 and u.name == "u"
    assert {c.run_dir.parent.name for c in u.cells} == {"a", "b"}  # each cell in its own study's folder
    assert [c.config for c in u.cells[:4]] == [c.config for c in a.cells]
    # a's cells have no train.ratio in their grid: their config's 1.0 is used (and "1" matches it: parsed values)
    for only in ("train.ratio=1.0,method=prompt-dt", "train.ratio=1,method=prompt-dt"):
        picked = sw.select_cells(sw.load_sweep(tmp_path / "u.yaml", [f"sweep.only={only}"]))
        assert [c.run_dir for c in picked] == [c.run_dir for c in a.cells if c.method == "prompt-dt"], only
    # a plain sweep takes a config key that its grid does not vary, too
    assert len(sw.select_cells(sw.load_sweep(tmp_path / "a.yaml", ["sweep.only=train.ratio=1.0"]))) == 4
    with pytest.raises(ConfigError, match="nor config keys"):
        sw.select_cells(sw.load_sweep(tmp_path / "a.yaml", ["sweep.only=train.nope=1"]))
    # the command line reaches every included cell
    u2 = sw.load_sweep(tmp_path / "u.yaml", ["train.lr=0.005"])
    assert all(c.config.train.lr == 0.005 for c in u2.cells)


def test_a_sweep_of_sweeps_refuses_cells_of_its_own_and_cycles(tmp_path):
    _spec(tmp_path, "a")
    (tmp_path / "c1.yaml").write_text(yaml.safe_dump({"name": "c1", "include": ["c2.yaml"]}))
    (tmp_path / "c2.yaml").write_text(yaml.safe_dump({"name": "c2", "include": ["a.yaml", "c1.yaml"]}))
    with pytest.raises(ConfigError, match="includes it back"):
        sw.load_sweep(tmp_path / "c1.yaml")
    for bad, msg in (({"include": ["a.yaml"], "grid": {"method": ["prompt-dt"]}}, "takes no ['grid']"),
                     ({"include": ["u.yaml"]}, "includes itself"),
                     ({"include": ["a.yaml"], "collect": True}, "takes only 'collect: false'"),
                     ({"include": [{"file": "a.yaml"}]}, "an include entry is FILE"),
                     ({"include": ["missing.yaml"]}, "includes 'missing.yaml', but")):
        (tmp_path / "u.yaml").write_text(yaml.safe_dump({"name": "u", **bad}))
        with pytest.raises(ConfigError, match=re.escape(msg)):
            sw.load_sweep(tmp_path / "u.yaml")


def test_a_sweep_of_sweeps_runs_cells_of_one_config_in_two_studies_apart(tmp_path, monkeypatch):
    """Two studies that make the same config give two cells of one name in two folders: the union runs the one
    that is not done (it used to key cells by name, and a done twin hid it), and collects each distinct dataset
    once, only for the cells whose sweep collects."""
    a = sw.load_sweep(_spec(tmp_path, "a", grid={"method": ["prompt-dt"], "train.seed": [0]}, collect=True))
    b = sw.load_sweep(_spec(tmp_path, "b", grid={"method": ["prompt-dt"], "train.seed": [0]}))
    assert a.cells[0].config.name == b.cells[0].config.name and a.cells[0].run_dir != b.cells[0].run_dir
    (tmp_path / "u.yaml").write_text(yaml.safe_dump({"name": "u", "include": ["b.yaml", "a.yaml"],
                                                     "sweep": {"executor": "serial"}}))
    u = sw.load_sweep(tmp_path / "u.yaml")
    assert [c.collect for c in u.cells] == [False, True] and u.collect and u.families == ["point_robot"]
    _fake_done(u.cells[0])  # b's twin is done, a's is new
    ran, collected = [], []
    monkeypatch.setattr(sw, "run_cell", lambda config, progress=None: ran.append(config["runs_dir"]) or
                        {"run": config["name"], "mean": 0.0, "std": 0.0, "resumed_from": 0, "train_s": 0.0})
    import lpdt.collect.pipeline as pipeline

    monkeypatch.setattr(pipeline, "collect", lambda cfg, progress=True: collected.append(cfg.runs_dir))
    out = sw.run_sweep(u, progress=False)
    assert ran == [str(a.cells[0].run_dir.parent)] and collected == [str(a.cells[0].run_dir.parent)]
    assert [r["state"] for r in out] == ["skipped (done)", "ran"]
    off = tmp_path / "off.yaml"
    off.write_text(yaml.safe_dump({"name": "off", "include": ["a.yaml"], "collect": False}))
    assert not sw.load_sweep(off).collect and not any(c.collect for c in sw.load_sweep(off).cells)


def test_table1_cpu_is_the_union_of_the_family_studies():
    """configs/sweeps/table1_cpu.yaml: every row of the paper's Table 1 (its nine methods) at ratio 1.0, expert data,
    3 seeds, on all five families; every cell is a cell of its family's study sweep (so committed ones are
    done), and the cells committed under results/ are those the studies ran."""
    from lpdt.report.paper import PAPER_TABLE1

    sweeps = ROOT / "configs" / "sweeps"
    t = sw.load_sweep(sweeps / "table1_cpu.yaml")
    assert {c.config.train.ratio for c in t.cells} == {1.0} and {c.config.train.quality for c in t.cells} == {"expert"}
    methods = {"prompt-dt", "prompt-rein", "corro", "csro", "meta-dt", "lpdt-classifier", "lpdt-infonce", "lpdt-rein",
               "lpdt-rein-infonce"}
    assert methods == set(PAPER_TABLE1)  # no paper row left out
    rein = [c for c in t.cells if c.method.startswith("lpdt-rein")]
    assert {(c.config.model.variant, c.config.model.reg) for c in rein} == {("reinformer", "classifier"),
                                                                             ("reinformer", "infonce")}
    fams = ["point_robot", "cheetah_dir", "cheetah_vel", "ant_dir", "reach"]
    assert t.families == fams and t.collect
    for fam in fams:
        mine = [c for c in t.cells if c.config.family == fam]
        assert {c.method for c in mine} == methods, fam
        assert all(c.collect for c in mine), fam
        for m in methods:
            assert sorted(c.config.train.seed for c in mine if c.method == m) == [0, 1, 2], (fam, m)
    r2 = {c.run_dir for c in sw.load_sweep(sweeps / "cheetah_cpu_r2.yaml").cells}
    dt_cheetah = [c for c in t.cells if c.config.family.startswith("cheetah")
                  and c.method not in ("corro", "csro", "prompt-rein", "lpdt-rein", "lpdt-rein-infonce")]
    assert dt_cheetah and all(c.run_dir in r2 for c in dt_cheetah)
    dt = [c for c in t.cells if c.method not in ("corro", "csro")]
    assert {c.config.train.steps for c in dt} == {2000} and {c.config.eval.episodes for c in dt} == {20}
    lpdt = [c for c in t.cells if c.method.startswith("lpdt")]
    assert {(c.config.model.backbone.n_layers_keep, c.config.model.backbone.lora_r) for c in lpdt} == {(2, 64)}
    assert {c.config.eval.target for c in t.cells if c.method == "meta-dt"} == {"dataset_max"}
    # Ant-dir: its CPU data preset's data, every method at each test direction's best offline return, CORRO and
    # CSRO at their references' Ant values
    ant = [c for c in t.cells if c.config.family == "ant_dir"]
    assert {c.config.data_dir for c in ant} == {"data/cpu-study"}
    assert {c.config.collect.task_frame for c in ant} == {True} and {c.config.train.batch_per_task for c in ant} == {1}
    assert {c.config.eval.target for c in ant} == {"dataset_max"}
    corro = next(c.config.model.corro for c in ant if c.method == "corro")
    assert (corro.cvae_hidden, corro.cvae_latent) == (128, 64)
    csro = next(c.config.model.csro for c in ant if c.method == "csro")
    assert (csro.club_weight, csro.penalty_init, csro.context_batch, csro.meta_batch) == (50, 500, 512, 10)


def test_report_of_a_sweep_reads_exactly_its_cells(tmp_path, capsys):
    """lpdt report --sweep FILE runs_dir=results: the committed cells of that sweep, not the other runs in the same
    folders (the depth probe's, ratio 0.1's); how many cells have not run is said on stderr (and nothing when
    every cell is done)."""
    from lpdt.cli import _sweep_run_dirs

    sweep = ROOT / "configs" / "sweeps" / "table1_cpu.yaml"
    found = _sweep_run_dirs(str(sweep), [str(ROOT / "results")])
    assert found and all("-r1.0_" in Path(d).name for d in found)
    assert not any("-l8_" in d or "-l30_" in d for d in found)
    cells = {str(c.run_dir) for c in sw.load_sweep(sweep, [f"runs_dir={ROOT / 'results'}"]).cells}
    assert set(found) <= cells
    err = capsys.readouterr().err
    assert ("cells of sweep table1-cpu are not done" in err) == (len(found) < len(cells))
    # a runs folder holding one study of the table: its cells found, the others counted as not done
    (tmp_path / "part").mkdir()
    (tmp_path / "part" / "ant-dir-cpu-table1").symlink_to(ROOT / "results" / "ant-dir-cpu-table1")
    part = _sweep_run_dirs(str(sweep), [str(tmp_path / "part")])
    assert part and all("/ant-dir-cpu-table1/" in d for d in part) and len(part) == 21
    assert f"{len(cells) - 21} of the {len(cells)} cells of sweep table1-cpu are not done" in capsys.readouterr().err
    assert main(["report", "--sweep", str(sweep), f"runs_dir={ROOT / 'results'}", "--table", "1"]) == 0
    out = capsys.readouterr().out
    table = out.split("**Table 1: return on the test tasks", 1)[1].split("\n\n", 2)[1]
    assert "cheetah_dir" in table.splitlines()[0] and "point_robot" in table.splitlines()[0]
    rows = {ln.split("|")[1].strip() for ln in table.splitlines()[2:]}
    assert {"prompt-dt", "lpdt-classifier", "corro", "csro"} <= rows and not any("-l8" in r for r in rows)
    with pytest.raises(ConfigError, match="one runs_dir=DIR at most"):
        _sweep_run_dirs(str(sweep), ["a", "b"])
    with pytest.raises(ConfigError, match="is done under"):
        _sweep_run_dirs(str(sweep), [str(tmp_path)])
    # a folder of another config (a stale study) is not reported as the cell: it is named on stderr
    (c,) = sw.select_cells(sw.load_sweep(sweep, [f"runs_dir={tmp_path}", "sweep.only=family=point_robot,"
                                                 "method=prompt-dt,train.seed=0"]))
    _fake_done(c)
    cfg = yaml.safe_load((c.run_dir / "config.yaml").read_text())
    cfg["train"]["lr"] = 0.5
    (c.run_dir / "config.yaml").write_text(yaml.safe_dump(cfg))
    with pytest.raises(ConfigError, match="is done under"):
        _sweep_run_dirs(str(sweep), [str(tmp_path)])
    assert "was run with another config (train.lr" in capsys.readouterr().err


def test_a_context_learners_cost_scales_with_its_own_batch():
    """--list estimates a CORRO/CSRO cell from its transitions per update (meta_batch tasks, at most the
    training tasks, x batch_size), not from DT sequences."""
    from lpdt.config import make_config
    from lpdt.learners import get_learner

    for variant, extra in (("corro", 0), ("csro", 100)):
        own = [f"model.{variant}.batch_size=96", f"model.{variant}.meta_batch=12"]
        c2 = make_config(None, ["family=cheetah_dir", f"model.variant={variant}", "model.reg=none", *own])
        c45 = make_config(None, ["family=point_robot", f"model.variant={variant}", "model.reg=none", *own])
        # CSRO: its context transitions (context_batch, 100 by default) per task, beside the RL batch
        assert sw._sizes(c2)[0] == 2 * (96 + extra) and sw._sizes(c45)[0] == 12 * (96 + extra), variant
        assert get_learner(c2).cost_key(c2) is None  # never estimated from a DT's cells
    dt = make_config(None, ["family=point_robot", "train.batch_per_task=3"])
    assert sw._sizes(dt)[0] == 3 * 45


def test_the_closing_report_hint_keeps_the_sweeps_runs_dir(tmp_path, fake_data, monkeypatch, capsys):
    import lpdt.eval.evaluate as ev

    monkeypatch.setattr(ev, "load_prompts", fake_data.load_prompts)
    path = write_sweep(tmp_path, grid={"method": ["prompt-dt"]})
    sw.run_sweep(sw.load_sweep(path))
    out = capsys.readouterr().out
    assert f"(lpdt report --sweep {path} runs_dir={tmp_path}/runs)" in out


def test_eval_steps_evaluate_earlier_checkpoints_and_a_cell_is_done_only_with_all(tmp_path, fake_data, monkeypatch):
    import lpdt.eval.evaluate as ev
    import lpdt.train.loop as loop
    from lpdt.config import make_config

    monkeypatch.setattr(ev, "load_prompts", fake_data.load_prompts)
    path = write_sweep(tmp_path, grid={"method": ["prompt-dt"]}, overrides=[f"runs_dir={tmp_path}/runs", *TINY,
                                                                           "eval.steps=[2]"])
    (cell,) = sw.load_sweep(path).cells
    sw.run_sweep(sw.load_sweep(path))
    run = cell.run_dir
    two, last = (json.loads((run / "eval" / f"{n}.json").read_text()) for n in ("2", "last"))
    assert (two["step"], two["checkpoint"], last["step"]) == (2, "2", 4) and two["episodes"] == last["episodes"]
    assert sw.cell_state(cell) == "done"
    (run / "eval" / "2.json").unlink()
    assert sw.cell_state(cell) == "stopped"
    seen = []
    real = ev.evaluate_run
    monkeypatch.setattr(ev, "evaluate_run", lambda r, e=None, **k: seen.append(e.checkpoint) or real(r, e, **k))
    monkeypatch.setattr(loop, "train", lambda *a, **k: pytest.fail("a trained cell was trained again"))
    sw.run_sweep(sw.load_sweep(path))
    assert seen == ["2"] and sw.cell_state(cell) == "done"  # only the missing checkpoint was evaluated
    with pytest.raises(ConfigError, match=r"eval.steps=\[3\]: step 3 is not a checkpoint of this run"):
        make_config(overrides=["train.steps=4", "train.ckpt_every=2", "eval.steps=[3]"])
    with pytest.raises(ConfigError, match="step 6 is not a checkpoint"):
        make_config(overrides=["train.steps=4", "train.ckpt_every=2", "eval.steps=[2,6]"])


def test_a_sweep_cell_says_what_it_does_as_it_goes(tmp_path, fake_data, monkeypatch, capsys):
    import lpdt.eval.evaluate as ev

    monkeypatch.setattr(ev, "load_prompts", fake_data.load_prompts)
    path = write_sweep(tmp_path, grid={"method": ["prompt-dt"]})
    (cell,) = sw.load_sweep(path).cells
    sw.run_sweep(sw.load_sweep(path), progress=False)
    out = capsys.readouterr().out
    name = cell.config.name
    assert f"{name}: training steps 1-4" in out and f"{name}: step 4/4 (" in out
    assert f"{name}: evaluating (1 seeds x 1 episodes a task)" in out


def test_a_cell_another_process_is_training_is_skipped_and_the_sweep_goes_on(tmp_path, monkeypatch, capsys):
    """run_cell on a run folder whose training lock another process holds: nothing is trained or written, the
    summary says busy and who holds it (so the sweep's other cells still run)."""
    import lpdt.train.loop as loop
    from lpdt.config import make_config, to_dict
    from tests.conftest import lock_held_elsewhere

    monkeypatch.setattr(loop, "train", lambda *a, **k: pytest.fail("a busy cell must not train"))
    cfg = make_config(overrides=[f"runs_dir={tmp_path}/runs", "name=busy"])
    run = tmp_path / "runs" / "busy"
    with lock_held_elsewhere(run / loop.RUN_LOCK) as pid:
        res = sw.run_cell(to_dict(cfg))
    assert res["run"] == "busy" and f"pid {pid}" in res["busy"]
    assert sorted(p.name for p in run.iterdir()) == [loop.RUN_LOCK]
    assert "busy: skipped, run" in capsys.readouterr().out
