"""Every YAML preset under configs/ builds; the paper presets carry Meta-DT's SAC settings."""

from __future__ import annotations

from pathlib import Path

import pytest

from lpdt.config import make_config

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
PRESETS = sorted([*(CONFIGS / "cpu").glob("*.yaml"), *(CONFIGS / "paper").glob("*.yaml")])  # sweeps: test_sweep.py
#: Meta-DT's configs/args_*.py: family -> (start_steps, lr, num_eval_episodes); replay 10000 everywhere
METADT_SAC = {
    "point_robot": (100, 3e-4, 10),
    "cheetah_vel": (2000, 3e-4, 5),
    "cheetah_dir": (10000, 3e-4, 5),
    "ant_dir": (2000, 3e-4, 5),
    "reach": (100, 3e-5, 5),
}


def test_there_are_presets() -> None:
    assert len(PRESETS) >= 19 and {p.parent.name for p in PRESETS} == {"cpu", "paper"}


#: what each preset trains: variant, regulariser, backbone (``scratch`` or lm/init/finetune; ``+text``:
#: prompt_embed=text), K, K*, lr, steps, LoRA r. A preset added, removed or changed must change this table.
PRESET_MODELS = {
    "cpu/ant_dir.yaml": ("dt", "none", "scratch", 20, 5, 0.001, 50, 16),
    "cpu/cheetah_dir.yaml": ("dt", "none", "scratch", 20, 5, 0.001, 50, 16),
    "cpu/cheetah_dir_corro.yaml": ("corro", "none", "scratch", 20, 5, 0.0001, 3_000, 16),
    "cpu/cheetah_dir_csro.yaml": ("csro", "none", "scratch", 20, 5, 0.0001, 1_000, 16),
    "cpu/ant_dir_data.yaml": ("dt", "none", "scratch", 20, 5, 0.0001, 50_000, 16),
    "cpu/cheetah_dir_data.yaml": ("dt", "none", "scratch", 20, 5, 0.0001, 50_000, 16),
    "cpu/cheetah_vel.yaml": ("dt", "none", "scratch", 20, 5, 0.001, 50, 16),
    "cpu/cheetah_vel_corro.yaml": ("corro", "none", "scratch", 20, 5, 0.0001, 2_000, 16),
    "cpu/cheetah_vel_csro.yaml": ("csro", "none", "scratch", 20, 5, 0.0001, 500, 16),
    "cpu/cheetah_vel_data.yaml": ("dt", "none", "scratch", 20, 5, 0.0001, 50_000, 16),
    "cpu/point_robot.yaml": ("dt", "none", "scratch", 20, 5, 0.001, 1_000, 16),
    "cpu/point_robot_corro.yaml": ("corro", "none", "scratch", 20, 5, 0.0001, 2_000, 16),
    "cpu/point_robot_csro.yaml": ("csro", "none", "scratch", 20, 5, 0.0001, 300, 16),
    "cpu/point_robot_edt.yaml": ("edt", "none", "scratch", 20, 5, 0.001, 1_000, 16),
    "cpu/point_robot_lpdt.yaml": ("dt", "classifier", "smollm2-135m/pretrained/lora", 20, 5, 0.001, 400, 16),
    "cpu/point_robot_metadt.yaml": ("metadt", "none", "scratch", 20, 5, 0.001, 1_000, 16),
    "cpu/point_robot_prompt_select.yaml": ("dt", "none", "scratch", 20, 5, 0.001, 1_000, 16),
    "cpu/point_robot_random_init.yaml": ("dt", "classifier", "smollm2-135m/random/full", 20, 5, 0.001, 400, 16),
    "cpu/point_robot_rein.yaml": ("reinformer", "none", "scratch", 20, 5, 0.001, 1_000, 16),
    "cpu/point_robot_text_embed.yaml": ("dt", "none", "scratch+text", 20, 5, 0.001, 1_000, 16),
    "cpu/reach.yaml": ("dt", "none", "scratch", 20, 5, 0.001, 50, 16),
    "cpu/reach_data.yaml": ("dt", "none", "scratch", 20, 5, 0.0001, 50_000, 16),
    "paper/ant_dir.yaml": ("dt", "classifier", "gpt2/pretrained/lora", 20, 5, 0.0001, 50_000, 16),
    "paper/ant_dir_corro.yaml": ("corro", "none", "scratch", 20, 5, 0.0001, 200_000, 16),
    "paper/ant_dir_csro.yaml": ("csro", "none", "scratch", 20, 5, 0.0001, 210_000, 16),
    "paper/ant_dir_edt.yaml": ("edt", "classifier", "gpt2/pretrained/lora", 20, 5, 0.0001, 50_000, 16),
    "paper/ant_dir_metadt.yaml": ("metadt", "none", "scratch", 20, 5, 5e-05, 500_000, 16),
    "paper/ant_dir_prompt_select.yaml": ("dt", "classifier", "gpt2/pretrained/lora", 20, 5, 0.0001, 50_000, 16),
    "paper/ant_dir_rein.yaml": ("reinformer", "classifier", "gpt2/pretrained/lora", 20, 5, 0.0001, 50_000, 16),
    "paper/ant_dir_text_embed.yaml": ("dt", "none", "scratch+text", 20, 5, 0.0001, 50_000, 16),
    "paper/cheetah_dir.yaml": ("dt", "classifier", "gpt2/pretrained/lora", 20, 5, 0.0001, 50_000, 16),
    "paper/cheetah_dir_corro.yaml": ("corro", "none", "scratch", 20, 5, 0.0001, 200_000, 16),
    "paper/cheetah_dir_csro.yaml": ("csro", "none", "scratch", 20, 5, 0.0001, 105_000, 16),
    "paper/cheetah_dir_metadt.yaml": ("metadt", "none", "scratch", 20, 5, 6e-06, 100_000, 16),
    "paper/cheetah_vel.yaml": ("dt", "classifier", "gpt2/pretrained/lora", 20, 5, 0.0001, 50_000, 16),
    "paper/cheetah_vel_corro.yaml": ("corro", "none", "scratch", 20, 5, 0.0001, 200_000, 16),
    "paper/cheetah_vel_csro.yaml": ("csro", "none", "scratch", 20, 5, 0.0001, 105_000, 16),
    "paper/cheetah_vel_metadt.yaml": ("metadt", "none", "scratch", 20, 5, 5e-05, 200_000, 16),
    "paper/point_robot.yaml": ("dt", "classifier", "gpt2/pretrained/lora", 20, 5, 0.0001, 50_000, 16),
    "paper/point_robot_corro.yaml": ("corro", "none", "scratch", 20, 5, 0.0001, 200_000, 16),
    "paper/point_robot_csro.yaml": ("csro", "none", "scratch", 20, 5, 0.0001, 65_000, 16),
    "paper/point_robot_metadt.yaml": ("metadt", "none", "scratch", 20, 5, 0.0001, 100_000, 16),
    "paper/reach.yaml": ("dt", "classifier", "gpt2/pretrained/lora", 20, 5, 0.0001, 50_000, 16),
    "paper/reach_corro.yaml": ("corro", "none", "scratch", 20, 5, 0.0001, 200_000, 16),
    "paper/reach_csro.yaml": ("csro", "none", "scratch", 20, 5, 0.0001, 105_000, 16),
    "paper/reach_metadt.yaml": ("metadt", "none", "scratch", 20, 5, 1e-07, 300_000, 16),
}


def test_every_preset_is_in_the_table() -> None:
    assert sorted(PRESET_MODELS) == [str(p.relative_to(CONFIGS)) for p in PRESETS]


@pytest.mark.parametrize("preset", PRESETS, ids=[str(p.relative_to(CONFIGS)) for p in PRESETS])
def test_preset_builds(preset: Path) -> None:
    """Each preset builds, for the family its file is named after, with the model and schedule of the table."""
    cfg = make_config(preset)
    assert cfg.family and cfg.family_tasks == ""
    assert preset.stem == cfg.family or preset.stem.startswith(cfg.family + "_")
    m, b = cfg.model, cfg.model.backbone
    backbone = ("scratch" if b.kind == "scratch" else f"{b.lm}/{b.init}/{b.finetune}") + (
        "+text" if m.prompt_embed == "text" else "")
    got = (m.variant, m.reg, backbone, m.context_len, m.prompt_len, cfg.train.lr, cfg.train.steps, b.lora_r)
    assert got == PRESET_MODELS[str(preset.relative_to(CONFIGS))]


@pytest.mark.parametrize("preset", sorted((CONFIGS / "paper").glob("*.yaml")), ids=lambda p: p.name)
def test_paper_presets_use_metadt_sac_settings(preset: Path) -> None:
    cfg = make_config(preset)
    c = cfg.collect
    start, lr, eval_episodes = METADT_SAC[cfg.family]
    assert (c.learning_starts, c.lr, c.checkpoint_eval_episodes) == (start, lr, eval_episodes)
    assert (c.buffer_size, c.hidden, c.batch_size, c.gamma, c.tau, c.ent_coef) == (10_000, 128, 256, 0.99, 0.005, 0.2)
    assert (c.episodes, c.prompt_episodes, c.sac_steps) == (100, 5, None)


METADT_POLICY = {  # NJU-RL/Meta-DT configs/args_*.py: dt_lr, max_step, warm_train, context_train_epochs
    "point_robot": (1e-4, 100_000, 20_000, 301), "cheetah_vel": (5e-5, 200_000, 20_000, 601),
    "cheetah_dir": (6e-6, 100_000, 20_000, 601), "ant_dir": (5e-5, 500_000, 70_000, 601),
    "reach": (1e-7, 300_000, 100_000, 601),
}


@pytest.mark.parametrize("family", sorted(METADT_POLICY))
def test_metadt_paper_presets_are_metadts_own_settings(family: str) -> None:
    from lpdt.envs import get_family

    cfg = make_config(CONFIGS / "paper" / f"{family}_metadt.yaml")
    lr, steps, warm, epochs = METADT_POLICY[family]
    m, t = cfg.model, cfg.train
    assert (cfg.family, m.variant, m.reg, m.metadt.prompt, m.metadt.state_weight) == (family, "metadt", "none",
                                                                                     "complementary", 0.0)
    assert (t.lr, t.steps, m.metadt.no_prompt_steps, t.warmup_steps, t.weight_decay) == (lr, steps, warm, 10_000, 1e-4)
    assert (m.metadt.context_dim, m.metadt.context_hidden, m.metadt.horizon, m.metadt.wm_lr) == (16, 128, 4, 1e-3)
    fam = get_family(family)
    transitions = len(fam.train_tasks) * cfg.collect.episodes * fam.max_episode_steps
    assert m.metadt.wm_steps == epochs * -(-transitions // 128) and m.metadt.wm_batch_size == 128
    assert abs(t.batch_per_task * len(fam.train_tasks) - 128) < len(fam.train_tasks)  # meta_dt_batch_size 128
    assert cfg.eval.target == "dataset_max" and (m.context_len, m.prompt_len) == (20, 5)


CORRO_PAPER = {  # PKU-RL/CORRO: SAC hidden, CVAE hidden / latent (offline_rl_config, relabel_model_config)
    "point_robot": ((64, 64), 64, 5), "cheetah_vel": ((256, 256), 64, 5), "cheetah_dir": ((256, 256), 64, 5),
    "ant_dir": ((256, 256), 128, 64),
    "reach": ((256, 256), 64, 5),  # no Meta-World config: its Cheetah-vel values
}
CSRO_PAPER = {  # MoreanP/CSRO configs/*.json: CLUB weight, BRAC, alpha_0, reward scale, gamma, context, tasks, steps
    "point_robot": (25, False, 500, 100, 0.9, 1024, 16, 65_000),
    "cheetah_vel": (10, True, 50, 5, 0.99, 100, 16, 105_000),
    "cheetah_dir": (10, True, 50, 5, 0.99, 100, 16, 105_000),  # no Cheetah-dir config: its Cheetah-vel values
    "ant_dir": (50, True, 500, 5, 0.99, 512, 10, 210_000),  # no Ant-dir config: its Ant-goal values
    "reach": (10, True, 50, 5, 0.99, 100, 16, 105_000),  # no Meta-World config: its Cheetah-vel values
}


@pytest.mark.parametrize("family", sorted(CORRO_PAPER))
def test_corro_paper_presets_are_corros_own_settings(family: str) -> None:
    cfg = make_config(CONFIGS / "paper" / f"{family}_corro.yaml")
    c = cfg.model.corro
    assert (cfg.family, cfg.model.variant, cfg.model.reg) == (family, "corro", "none")
    assert (c.hidden, c.cvae_hidden, c.cvae_latent) == CORRO_PAPER[family]
    assert (c.z_dim, c.encoder_hidden, c.negatives, c.negatives_n, c.temperature, c.cvae_beta) == (
        5, (64, 64), "generative", 16, 0.1, 0.2)
    assert (c.lr, c.gamma, c.tau, c.alpha, c.meta_batch, c.batch_size, c.encoder_batch_size) == (
        3e-4, 0.99, 0.005, 0.2, 16, 256, 64)
    assert (cfg.train.steps, c.encoder_steps, c.cql_weight) == (200_000, 180_000, 0.0)


@pytest.mark.parametrize("family", sorted(CSRO_PAPER))
def test_csro_paper_presets_are_csros_own_settings(family: str) -> None:
    cfg = make_config(CONFIGS / "paper" / f"{family}_csro.yaml")
    c = cfg.model.csro
    assert (cfg.family, cfg.model.variant, cfg.model.reg) == (family, "csro", "none")
    assert (c.club_weight, c.brac, c.penalty_init, c.reward_scale, c.gamma, c.context_batch, c.meta_batch,
            cfg.train.steps) == CSRO_PAPER[family]
    assert (c.z_dim, c.encoder_hidden, c.club_hidden, c.hidden, c.focal_weight, c.club_fit_weight) == (
        20, (200, 200, 200), (200, 200, 200), (256, 256, 256), 10.0, 10.0)
    assert (c.lr, c.dual_lr, c.dual_steps, c.penalty_max, c.penalty_target, c.tau, c.batch_size) == (
        3e-4, 1e-4, 3, 2000.0, 0.05, 0.005, 256)


@pytest.mark.parametrize("family", ["cheetah_dir", "cheetah_vel"])
@pytest.mark.parametrize("method", ["corro", "csro"])
def test_cheetah_cpu_presets_of_the_context_methods_read_the_studys_data(family: str, method: str) -> None:
    """Their data are the Cheetah study's: the same data folder and collect settings as its data preset."""
    cfg = make_config(CONFIGS / "cpu" / f"{family}_{method}.yaml")
    data = make_config(CONFIGS / "cpu" / f"{family}_data.yaml")
    assert (cfg.family, cfg.data_dir, cfg.collect) == (data.family, data.data_dir, data.collect)
    assert (cfg.model.variant, cfg.model.reg, cfg.train.quality) == (method, "none", "expert")
