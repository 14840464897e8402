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


@pytest.mark.parametrize("preset", PRESETS, ids=[str(p.relative_to(CONFIGS)) for p in PRESETS])
def test_preset_builds(preset: Path) -> None:
    cfg = make_config(preset)
    assert cfg.family and cfg.family_tasks == ""


@pytest.mark.parametrize("preset", sorted((CONFIGS / "paper").glob("*.yaml")), ids=lambda p: p.name)
def test_paper_presets_use_metadt_sac_settings(preset: Path) -> None:
    cfg = make_config(preset)
    c = cfg.collect
    start, lr, eval_episodes = METADT_SAC[cfg.family]
    assert (c.learning_starts, c.lr, c.checkpoint_eval_episodes) == (start, lr, eval_episodes)
    assert (c.buffer_size, c.hidden, c.batch_size, c.gamma, c.tau, c.ent_coef) == (10_000, 128, 256, 0.99, 0.005, 0.2)
    assert (c.episodes, c.prompt_episodes, c.sac_steps) == (100, 5, None)
