"""Meta-DT's learner: the DT learner with a world-model stage first, z_t in every state token and the
complementary prompt (``model.py``, ``worldmodel.py``, ``policy.py``)."""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn

from lpdt.config import Config, EvalConfig, ModelConfig
from lpdt.learners.base import TestPrompts
from lpdt.methods.dt.learner import DTLearner
from lpdt.methods.dt.sampler import PromptBatchSampler
from lpdt.methods.metadt.model import MetaDT
from lpdt.methods.metadt.policy import MetaDTPolicy, complementary_prompts, own_rollout_prompts
from lpdt.methods.metadt.sampler import MetaDTSampler, metadt_sampler_args
from lpdt.methods.metadt.worldmodel import prepare_metadt

if TYPE_CHECKING:
    from lpdt.data.arrays import StateNorm
    from lpdt.data.storage import Episode
    from lpdt.envs.base import TaskFamily
    from lpdt.envs.rollout import Policy
    from lpdt.runs import RunInfo


class MetaDTLearner(DTLearner):
    """Meta-DT: a world-model stage first, then the policy with z_t in every state token and the
    complementary prompt (``model.py``, ``worldmodel.py``, ``policy.py``)."""

    variant = "metadt"
    model_cls = MetaDT
    baseline = False

    def reference_prompt_form(self, m: ModelConfig) -> tuple[str, str]:
        """Meta-DT's prompt: the episode's return-to-go (NJU-RL/Meta-DT ``meta_dt/dataset.py``), on any backbone;
        its window is its own (complementary), the ``random`` here only fills the field."""
        return ("episode", "random")

    def evaluates_own(self, cfg: Config, ecfg: EvalConfig) -> bool:
        """``eval.metadt_prompt_source=own`` on a few-shot Meta-DT: the prompt from its own prompt-free episodes."""
        return cfg.model.metadt.prompt != "none" and ecfg.metadt_prompt_source == "own"

    def cost_key(self, cfg: Config) -> str | None:
        """None: its world-model stage makes it cost more than its backbone alone."""
        return None

    def label(self, cfg: Config) -> str:
        """``meta-dt``, ``meta-dt-zero-shot``, ``meta-dt-classifier``, ``lpdt-<lm>-<finetune>-<reg>-meta-dt``."""
        m, bb = cfg.model, cfg.model.backbone
        short = "-meta-dt" + ("-zero-shot" if m.metadt.prompt == "none" else "")
        if bb.kind == "scratch":
            label = short.lstrip("-") + ("" if m.reg == "none" else f"-{m.reg}")
        else:
            lm = bb.lm.rstrip("/").split("/")[-1].removesuffix(".gguf")
            head = "lpdt" if bb.init == "pretrained" else "random-init"
            label = f"{head}-{lm}-{bb.finetune}-{m.reg}{short}"
        return label + ("-textemb" if m.prompt_embed == "text" else "")

    def sampler_kind(self, cfg: Config) -> tuple[type[PromptBatchSampler], dict[str, Any]]:
        return MetaDTSampler, metadt_sampler_args(cfg)

    def prepare(self, cfg: Config, model: nn.Module, sampler: Any, run_dir: Path, device: torch.device,
                progress: bool = True) -> None:
        """Meta-DT's world-model stage (``worldmodel.py``), then the prompt windows' scores."""
        prepare_metadt(cfg, model, sampler, run_dir, device, progress)  # type: ignore[arg-type]

    def test_prompts(self, model: nn.Module, cfg: Config, ecfg: EvalConfig, fam: TaskFamily,
                     prompts: Mapping[int, Sequence[Episode]], tasks: list[int], rng: np.random.Generator, seed: int,
                     norm: StateNorm, info: RunInfo, target: float | np.ndarray, device: torch.device,
                     policy: Callable[[list[dict[str, np.ndarray]]], Policy]) -> TestPrompts:
        """The world model's complementary window of a test-task demonstration (``eval.metadt_prompt_source=
        demos``) or of the agent's own prompt-free episodes (``own``); ``eval.prompt=select`` as for Prompt-DT."""
        if ecfg.prompt == "select":
            return super().test_prompts(model, cfg, ecfg, fam, prompts, tasks, rng, seed, norm, info, target, device,
                                        policy)
        tic = time.perf_counter()
        own = 0
        if ecfg.metadt_prompt_source == "own" and cfg.model.metadt.prompt != "none":
            windows, own = own_rollout_prompts(model, cfg, ecfg, fam, norm, info.rtg_scale, target, tasks, rng, seed,
                                               device)
        else:
            windows = complementary_prompts(model, cfg, norm, prompts, tasks, rng, device)
        return TestPrompts(windows, own, prompt_s=time.perf_counter() - tic)

    def make_policy(self, model: nn.Module, mcfg: ModelConfig, ecfg: EvalConfig,
                    env_prompts: list[dict[str, np.ndarray]], norm: StateNorm, rtg_scale: float,
                    target: float | np.ndarray, max_steps: int, act_dim: int, device: torch.device | str) -> Policy:
        args = (model, env_prompts, norm, rtg_scale, target, mcfg.context_len, max_steps, act_dim, device)
        return MetaDTPolicy(*args, horizon=mcfg.metadt.horizon, use_prompt=mcfg.metadt.prompt != "none")

    def result_extras(self, cfg: Config, ecfg: EvalConfig, per_seed: list[dict[str, Any]]) -> dict[str, Any]:
        """The world model's prompt choice (its seconds per seed) and where the prompt came from."""
        out: dict[str, Any] = {"rein_inference": ecfg.rein_inference, "metadt_prompt": cfg.model.metadt.prompt,
                               "timing": {"prompt_s": [s.get("prompt_s", 0.0) for s in per_seed]}}
        if cfg.model.metadt.prompt != "none":
            out["metadt_prompt_source"] = ecfg.metadt_prompt_source
            if ecfg.metadt_prompt_source == "own" and ecfg.prompt != "select":
                out["online_episodes_per_task"] = ecfg.metadt_own_episodes
        return out
