"""Cells: grouped by config minus seed and name (not by name), method labels, statistics over training seeds."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from lpdt.config import make_config
from lpdt.report.cells import build_cells, method_label
from lpdt.report.load import load_runs
from lpdt.report.stats import bootstrap_ci
from tests.report.helpers import LPDT_CLS, make_run, refs


def test_cells_group_by_config_not_by_name(tmp_path: Path) -> None:
    # names carry no seed pattern; the two lr=1e-4 runs differ only in train.seed (and the init seed
    # resolved from it), the third differs in train.lr
    make_run(tmp_path, "alpha", {"45": -10.0, "46": -10.0}, seed=0)
    make_run(tmp_path, "beta", {"45": -12.0, "46": -14.0}, seed=1)
    make_run(tmp_path, "gamma", {"45": -14.0, "46": -16.0}, seed=2)
    make_run(tmp_path, "delta", {"45": -3.0, "46": -5.0}, "train.lr=0.001", seed=0)
    cells = build_cells(load_runs([tmp_path]).runs, reps=500)
    by = {c.label: c for c in cells}
    assert set(by) == {"prompt-dt (train.lr=0.0001)", "prompt-dt (train.lr=0.001)"}
    c = by["prompt-dt (train.lr=0.0001)"]
    assert [r.name for r in c.runs] == ["alpha", "beta", "gamma"] and c.seeds == [0, 1, 2]
    assert c.scores == [-10.0, -13.0, -15.0]
    assert c.mean == pytest.approx(-38 / 3) and c.std == pytest.approx(np.std([-10.0, -13.0, -15.0]))
    assert c.ci == bootstrap_ci([-10.0, -13.0, -15.0], reps=500)
    assert c.per_task() == {"45": -12.0, "46": pytest.approx(-40 / 3)}
    assert not c.few_seeds and not c.notes
    lone = by["prompt-dt (train.lr=0.001)"]
    assert lone.few_seeds and "only 1 training seed (< 3)" in lone.notes[0] and lone.ci == (-4.0, -4.0)


def test_logging_settings_and_nesting_do_not_split_a_cell(tmp_path: Path) -> None:
    make_run(tmp_path, "a", {"45": 1.0}, seed=0)
    make_run(tmp_path / "sweep" / "deeper", "b", {"45": 2.0}, "train.eval_every=5", "train.log_every=7",
             "collect.workers=1", "device=cpu", seed=1)
    (c,) = build_cells(load_runs([tmp_path]).runs, reps=10)
    assert [r.name for r in c.runs] == ["a", "b"] and c.label == "prompt-dt"


def test_a_fixed_init_seed_is_part_of_the_cell(tmp_path: Path) -> None:
    make_run(tmp_path, "a", {"45": 1.0}, "model.backbone.init_seed=7", seed=0)
    make_run(tmp_path, "b", {"45": 2.0}, "model.backbone.init_seed=7", seed=1)
    make_run(tmp_path, "c", {"45": 3.0}, seed=2)
    cells = build_cells(load_runs([tmp_path]).runs, reps=10)
    assert sorted(c.n for c in cells) == [1, 2]


def test_normalised_cell_scores_and_the_note_when_a_run_has_no_references(tmp_path: Path) -> None:
    r = refs({"45": -20.0, "46": -20.0}, {"45": 0.0, "46": -10.0})
    make_run(tmp_path, "a", {"45": -10.0, "46": -15.0}, seed=0, references=r)  # 50, 50
    make_run(tmp_path, "b", {"45": -5.0, "46": -10.0}, seed=1, references=r)  # 75, 100
    make_run(tmp_path, "c", {"45": -10.0, "46": -10.0}, "train.lr=0.01", seed=0)
    by = {c.label: c for c in build_cells(load_runs([tmp_path]).runs, reps=200)}
    c = by["prompt-dt (train.lr=0.0001)"]
    assert c.norm_scores == [50.0, 87.5] and c.norm_mean == 68.75 and c.norm_std == 18.75
    bare = by["prompt-dt (train.lr=0.01)"]
    assert bare.norm_scores is None and "c: no reference returns in its eval file" in bare.norm_note


@pytest.mark.parametrize(("overrides", "label"), [
    ([], "prompt-dt"),
    (["model.variant=reinformer"], "prompt-rein"),
    (["model.variant=edt"], "prompt-edt"),
    (["model.reg=infonce"], "prompt-dt-infonce"),
    (LPDT_CLS, "lpdt-classifier"),
    (["model.backbone.kind=pretrained", "model.reg=none"], "lpdt"),
    (["model.backbone.kind=pretrained", "model.backbone.init=random", "model.backbone.finetune=full",
      "model.reg=classifier"], "random-init"),
    (["model.backbone.kind=pretrained", "model.backbone.lm=gpt2", "model.backbone.finetune=full",
      "model.reg=infonce"], "lpdt-gpt2-full-infonce"),
    (["model.backbone.kind=pretrained", "model.backbone.lm=Qwen/Qwen2.5-0.5B", "model.backbone.init=random",
      "model.reg=none"], "random-init-Qwen2.5-0.5B-lora-none"),
    (["model.backbone.kind=pretrained", "model.reg=classifier", "model.variant=reinformer"], "lpdt-rein"),
    (LPDT_CLS + ["model.prompt_embed=text"], "lpdt-smollm2-135m-lora-classifier-textemb"),
    (["model.variant=metadt"], "meta-dt"),
    (["model.variant=metadt", "model.metadt.prompt=none"], "meta-dt-zero-shot"),
    (["model.variant=metadt", "model.backbone.kind=pretrained"], "lpdt-meta-dt"),
    (["model.variant=metadt", "model.reg=infonce", "model.backbone.n_head=2"], "meta-dt-infonce"),
    (["model.variant=metadt", "model.backbone.kind=pretrained", "model.backbone.finetune=full",
      "model.metadt.prompt=none"], "lpdt-smollm2-135m-full-none-meta-dt-zero-shot"),
])
def test_method_labels_from_the_config(overrides: list[str], label: str) -> None:
    assert method_label(make_config(overrides=overrides)) == label
