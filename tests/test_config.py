"""The config system: one table of allowed values, clear errors, every shipped preset loads."""

import pytest

from lpdt.cli import main
from lpdt.config import BackboneConfig, TrainConfig, allowed, describe_fields, make_config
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
    """Every str field with a closed set of values has its choices (the tables of config.py or of its method's options
    section); every int/float field is ranged or listed free."""
    free = {"name", "method", "data_dir", "runs_dir", "family", "family_tasks", "model.backbone.lm", "model.text_lm",
            "eval.target", "model.backbone.position_embeddings", "train.wandb_project", "eval.label"}
    for key, default, _doc in describe_fields():
        if key in free or default in ("True", "False"):
            continue
        assert allowed(key) or key == "eval.checkpoint", f"{key} has no allowed values"


def test_prompt_form_resolves_to_each_methods_reference_code():
    from lpdt.config import make_config
    from lpdt.methods import method_overrides
    from lpdt.methods.dt.learner import resolve_prompt_form

    want = {"prompt-dt": ("episode", "end"), "lpdt-classifier": ("window", "random"),
            "lpdt-infonce": ("window", "random"), "random-init": ("window", "random"),
            "prompt-rein": ("window", "random"), "meta-dt": ("episode", "random")}
    for method, form in want.items():
        assert resolve_prompt_form(make_config(overrides=method_overrides(method)).model) == form, method
    explicit = make_config(overrides=["model.prompt_rtg=window", "model.prompt_window=end"]).model
    assert resolve_prompt_form(explicit) == ("window", "end")


def test_a_saved_run_without_the_round_two_keys_reads_as_what_it_ran():
    """Runs made before fidelity round two lack its keys; they ran the pre-round-two forms (the committed
    study's cells keep their names: tests/test_sweep.py::test_committed_cheetah_study_counts_as_done)."""
    from lpdt.config import config_from_dict, legacy_values, saved_run_config, to_dict
    from lpdt.runs import config_hash

    old = to_dict(make_config(overrides=["model.reg=infonce", "model.reg_hidden=128", "model.infonce_temperature=1.0"]))
    for key in legacy_values():  # every option newer than those runs (any depth: model.backbone.final_norm)
        *path, name = key.split(".")
        node = old
        for part in path:
            node = node[part]
        node.pop(name)
    cfg = config_from_dict(saved_run_config(old))
    assert (cfg.model.backbone.final_norm, cfg.model.backbone.lm_dropout) == ("keep", None)
    assert (cfg.model.reg_arch, cfg.model.infonce_pairs, cfg.model.prompt_rtg, cfg.model.prompt_window) == (
        "deep", "all", "episode", "random")
    assert cfg.model.reg_head_trainable is True
    assert (cfg.model.corro.actions, cfg.model.csro.actions) == ("env", "env")  # a method section's own LEGACY
    assert "reg_arch" not in old["model"]  # a copy: the saved dict is left as it was
    # the defaults (the reference forms) name another run than the pre-round-two forms
    new = make_config(overrides=["model.reg=infonce", "model.reg_hidden=128", "model.infonce_temperature=1.0"])
    assert config_hash(new) != config_hash(cfg)


def test_eval_target_takes_a_number_the_family_default_or_dataset_max():
    from lpdt.config import EvalConfig

    assert EvalConfig(target="dataset_max").target == "dataset_max"
    assert make_config(overrides=["eval.target=1500"]).eval.target == 1500.0
    with pytest.raises(ConfigError, match="dataset_max"):
        make_config(overrides=["eval.target=best"])
