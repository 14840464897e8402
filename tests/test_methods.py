"""Named methods: every one builds a valid config, and the controls are the documented ones."""

import pytest

from lpdt.config import make_config
from lpdt.errors import ConfigError
from lpdt.methods import METHODS, method_overrides


@pytest.mark.parametrize("name", list(METHODS))
def test_every_method_builds(name):
    cfg = make_config(overrides=method_overrides(name))
    assert (cfg.model.backbone.kind == "scratch") == name.startswith(("prompt-", "meta-dt", "corro", "csro"))


def test_the_metadt_methods():
    few, zero, lm = (make_config(overrides=method_overrides(n)).model for n in ("meta-dt", "meta-dt-zero-shot",
                                                                             "lpdt-meta-dt"))
    assert few.variant == zero.variant == lm.variant == "metadt" and few.reg == zero.reg == lm.reg == "none"
    assert (few.metadt.prompt, zero.metadt.prompt, lm.metadt.prompt) == ("complementary", "none", "complementary")
    assert (lm.backbone.kind, lm.backbone.init, lm.backbone.finetune) == ("pretrained", "pretrained", "lora")


def test_the_pretraining_controls():
    lpdt = make_config(overrides=method_overrides("lpdt-classifier")).model
    full = make_config(overrides=method_overrides("random-init")).model
    lora = make_config(overrides=method_overrides("random-init-lora")).model
    assert (lpdt.backbone.init, lpdt.backbone.finetune) == ("pretrained", "lora")
    assert (full.backbone.init, full.backbone.finetune) == ("random", "full")  # the fair control
    assert (lora.backbone.init, lora.backbone.finetune) == ("random", "lora")  # the named second one
    assert lpdt.reg == full.reg == lora.reg == "classifier"  # they differ in the backbone only


def test_unknown_method():
    with pytest.raises(ConfigError, match="known methods"):
        method_overrides("lpdt-magic")


def test_the_context_based_baselines():
    for name in ("corro", "csro"):
        m = make_config(overrides=method_overrides(name)).model
        assert (m.variant, m.reg) == (name, "none")
    with pytest.raises(ConfigError, match="model.reg=none"):
        make_config(overrides=[*method_overrides("corro"), "model.reg=classifier"])
