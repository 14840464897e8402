"""The method seam: one registered learner per model.variant, no silent fallback, no import cycle."""

from __future__ import annotations

import subprocess
import sys

import pytest

from lpdt import registry
from lpdt.config import ModelConfig, allowed, make_config
from lpdt.errors import ConfigError
from lpdt.registry import foreign_sections, get_learner


def test_every_variant_has_exactly_its_learner():
    LEARNERS = {v: get_learner(v) for v in registry.variants()}  # noqa: N806
    assert allowed("model.variant") == "one of " + ", ".join(registry.variants())
    assert sorted(LEARNERS) == ["corro", "csro", "dt", "edt", "metadt", "reinformer"]
    for name, learner in LEARNERS.items():
        assert learner.variant == name


def test_an_unknown_variant_is_one_clear_error_not_a_fallback(monkeypatch):
    from lpdt.eval.evaluate import make_policy

    with pytest.raises(ConfigError, match="has no learner; known: corro, csro, dt"):
        get_learner("magic")
    cfg = ModelConfig()
    object.__setattr__(cfg, "variant", "magic")  # what a config from another version could hold
    with pytest.raises(ConfigError, match="magic"):
        make_policy(None, cfg, make_config().eval, [], None, 1.0, 0.0, 10, 2)


def test_each_learner_owns_its_option_group():
    assert set(registry.sections()) == {"metadt", "corro", "csro"}
    assert foreign_sections("dt") == ("metadt", "corro", "csro")
    assert foreign_sections("metadt") == ("corro", "csro") and foreign_sections("csro") == ("metadt", "corro")


@pytest.mark.parametrize("module", ["lpdt.eval.evaluate", "lpdt.methods.metadt.worldmodel", "lpdt.runs",
                                    "lpdt.report.build"])
def test_evaluation_and_stages_do_not_import_the_training_loop(module):
    """The run-folder protocol lives in lpdt.runs: reading or evaluating a run never imports train/loop.py."""
    code = f"import sys, {module}; sys.exit('lpdt.train.loop' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0


def test_a_sweep_cell_stores_its_method_name():
    from pathlib import Path

    from lpdt.sweep import load_sweep

    sweep = load_sweep(Path(__file__).resolve().parents[2] / "configs" / "sweeps" / "point_robot_cpu_context.yaml")
    assert {c.method for c in sweep.cells} == {c.config.method for c in sweep.cells} == {"corro", "csro"}
    assert {c.config.model.variant for c in sweep.cells} == {"corro", "csro"}
