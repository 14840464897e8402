"""The config system: one table of allowed values, clear errors, every shipped preset loads."""

import pytest

from lpdt.cli import main
from lpdt.config import _CHOICES, _RANGES, BackboneConfig, TrainConfig, describe_fields, make_config
from lpdt.errors import ConfigError

# every shipped preset loading: tests/test_presets.py


@pytest.mark.parametrize(
    ("override", "needle"),
    [
        ("train.log_every=0", "train.log_every=0 is out of range"),
        ("train.ckpt_every=0", "train.ckpt_every"),
        ("eval.episodes=0", "eval.episodes"),
        ("train.steps=-5", "train.steps"),
        ("train.warmup_steps=-1", "train.warmup_steps"),
        ("train.ratio=0", "train.ratio"),
        ("train.ratio=1.5", "train.ratio"),
        ("collect.episodes=0", "collect.episodes"),
        ("collect.tau=0", "collect.tau"),
        ("collect.tasks=[1,-2]", "collect.tasks"),
        ("collect.qualities=[expert,best]", "collect.qualities"),
        ("collect.matmul_precision=low", "collect.matmul_precision"),
        ("model.context_len=0", "model.context_len"),
        ("model.expectile=1", "model.expectile"),
        ("model.embed_dropout=1", "model.embed_dropout"),
        ("model.backbone.lora_r=0", "model.backbone.lora_r"),
        ("model.backbone.kind=rnn", "model.backbone.kind"),
        ("eval.seeds=[0,-1]", "eval.seeds"),
        ("eval.checkpoint=best", "eval.checkpoint"),
        ("model=x", "model is a section"),
        ("train=3", "train is a section"),
    ],
)
def test_bad_values_are_one_clear_error(override, needle, capsys):
    with pytest.raises(ConfigError, match=needle.replace(".", r"\.").replace("[", r"\[")):
        make_config(overrides=[override])
    assert main(["config", override]) == 2  # the CLI prints one line, no traceback
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:")


@pytest.mark.parametrize("pair", [["model=x", "model.reg=none"], ["model.reg=none", "model=x"],
                                  ["train.steps=3", "train.steps.x=1"]])
def test_conflicting_overrides(pair):
    with pytest.raises(ConfigError):
        make_config(overrides=pair)


def test_python_construction_is_checked_by_the_same_table():
    with pytest.raises(ConfigError, match="train.steps"):
        TrainConfig(steps=0)
    with pytest.raises(ConfigError, match="model.backbone.finetune"):
        BackboneConfig(finetune="adapters")


def test_one_table_covers_every_string_choice_and_number():
    """Every str field with a closed set of values is in _CHOICES; every int/float field is ranged or listed free."""
    free = {"name", "data_dir", "runs_dir", "family", "family_tasks", "model.backbone.lm", "model.text_lm",
            "eval.target", "model.backbone.position_embeddings", "train.wandb_project", "eval.label"}
    for key, default, _doc in describe_fields():
        if key in free or default in ("True", "False"):
            continue
        assert key in _CHOICES or key in _RANGES or key == "eval.checkpoint", f"{key} has no allowed values"
