"""The method seam: one :class:`Learner` per ``model.variant`` says everything method-specific.

The training loop (``train/loop.py``), the evaluation (``eval/evaluate.py``), the run-folder protocol
(``lpdt/runs/``) and the report ask the run's learner instead of comparing ``model.variant`` strings
(d3rlpy's per-algorithm implementation classes, in spirit). A learner says how to

========================  ==================================================================================
``run_tag``               name the run (``pdt_none``, ``lpdt-smollm2-135m-pretrained-lora_classifier``, ``corro``)
``resolve``               resolve ``auto`` options into the config a run stores
``result_label``          the eval file's name for an evaluation (``<checkpoint>[_select|_own][_<label>]``)
``make_sampler``          build the training batch sampler from the training tasks' data (:class:`TrainingData`)
``build_model``           build the model (one ``nn.Module``: every tensor a checkpoint holds)
``prepare``               run the stages before the main one (Meta-DT's world model; CORRO's encoder), resumably
``make_optimizer``        make the optimiser(s) (one object with ``state_dict`` / ``param_groups``, checkpointed)
``make_scheduler``        make the learning-rate schedule (None: none)
``make_update``           make one update step: ``update(batch) -> (loss parts, gradient norm | None)``
``test_prompts``          choose each test task's prompt / context for one evaluation seed
``make_policy``           make the evaluation policy over a batch of prompted envs
``result_extras``         add method-specific keys to the eval file
``param_counts``          count parameters for ``params.json`` (the compute table)
``label``                 name a run for the report when the run does not store its ``method``
========================  ==================================================================================

The learners live in their method family's package (``lpdt/methods/dt/learner.py``: ``dt``, ``reinformer``,
``edt``; ``lpdt/methods/metadt/learner.py``: ``metadt``; ``lpdt/methods/context/``: ``corro``, ``csro``). A new
method is one package that registers its learner (:func:`lpdt.registry.register`), its presets and its tests.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar, Protocol

import numpy as np
import torch
from torch import nn

from lpdt.config import Config, EvalConfig, ModelConfig
from lpdt.data.arrays import StateNorm, to_torch

if TYPE_CHECKING:
    from lpdt.data.storage import Episode
    from lpdt.envs.base import TaskFamily
    from lpdt.envs.rollout import Policy
    from lpdt.runs import RunInfo


class BatchSampler(Protocol):
    """What the training loop needs of a learner's sampler (resume restores its RNG exactly)."""

    def sample_torch(self, device: torch.device | str = "cpu") -> dict[str, torch.Tensor]: ...
    def rng_state(self) -> dict: ...
    def set_rng_state(self, state: dict) -> None: ...


class SeededSampler:
    """A sampler drawing from its own ``self.rng`` (a numpy Generator) through ``sample() -> arrays``: the torch
    batch and the RNG state the training loop checkpoints, so a resumed run draws the batches the uninterrupted
    run would have."""

    rng: np.random.Generator

    def sample(self) -> dict[str, np.ndarray]:
        raise NotImplementedError

    def sample_torch(self, device: torch.device | str = "cpu") -> dict[str, torch.Tensor]:
        """One batch as tensors on ``device``."""
        return to_torch(self.sample(), device)

    def rng_state(self) -> dict:
        return self.rng.bit_generator.state

    def set_rng_state(self, state: dict) -> None:
        self.rng.bit_generator.state = state


@dataclass
class TrainingData:
    """The training tasks' data as every learner receives it (``lpdt.train.loop.load_training_data``)."""

    family: TaskFamily
    tasks: list[int]
    """The family's training tasks."""
    episodes: dict[int, list[Episode]]
    """Task -> its offline episodes at ``train.quality`` and ``train.ratio``."""
    prompts: dict[int, list[Episode]]
    """Task -> its prompt (demonstration) episodes."""
    norm: StateNorm
    """State normalisation from the training tasks' episodes."""


@dataclass
class TestPrompts:
    """What a learner chose as each test task's prompt / context for one evaluation seed."""

    windows: dict[int, dict[str, np.ndarray]]
    """Test task -> its prompt (a K*-step window for the sequence models, transitions for CORRO / CSRO)."""
    online_episodes: int = 0
    """Online episodes spent choosing them (prompt selection, Meta-DT's own rollouts)."""
    prompt_s: float | None = None
    """Seconds spent choosing them, where the method computes at test time (Meta-DT's world model)."""
    extra: dict[str, Any] = field(default_factory=dict)
    """More keys for the seed's entry of the eval file (e.g. prompt selection's scores)."""
    env_prompts: list[dict[str, np.ndarray]] | None = None
    """One prompt / context per env (tasks × episodes, task-major) where they differ between a task's
    episodes (CSRO's own exploration); None: each task's ``windows`` entry for all its episodes."""


Update = Callable[[dict[str, torch.Tensor]], tuple[dict[str, torch.Tensor], "torch.Tensor | None"]]
"""One update step: batch -> (loss parts as detached 0-d tensors, ``loss`` among them; gradient norm or None)."""


class Learner:
    """Base class of a registered learner (see the module docstring); ``variant`` is its ``model.variant``."""

    variant: ClassVar[str] = ""
    prompted: ClassVar[bool] = True
    """Whether the policy is conditioned on a K*-step prompt window (``eval.prompt=select`` applies)."""

    # ------------------------------------------------------------------ naming and config
    def run_tag(self, cfg: Config) -> str:
        """The model part of a default run name."""
        return self.variant

    def resolve(self, cfg: Config) -> Config:
        """The config a run stores (``auto`` values resolved); the identity by default."""
        return cfg

    def label(self, cfg: Config) -> str:
        """The report's method label of a run that does not store its ``method``."""
        return self.variant

    def is_baseline(self, cfg: Config) -> bool:
        """Whether a run of this config is the report's baseline (Prompt-DT; the DT learner says); False here."""
        return False

    def step_batch(self, cfg: Config, n_train_tasks: int) -> int:
        """Samples in one training step (what a step's cost scales with; ``lpdt sweep --list`` estimates
        from it): ``train.batch_per_task`` sequences per training task by default."""
        return cfg.train.batch_per_task * n_train_tasks

    def cost_key(self, cfg: Config) -> str | None:
        """What a step's cost depends on besides :meth:`step_batch`, for ``lpdt sweep --list`` to estimate a
        method with no finished cell from other methods' cells with the same key; None (the default): estimated
        from its own method's cells only (learners with stages before the main one, or no sequence model)."""
        return None

    # ------------------------------------------------------------------ training
    def make_sampler(self, cfg: Config, data: TrainingData) -> BatchSampler:
        raise NotImplementedError

    def build_model(self, cfg: Config, info: RunInfo) -> nn.Module:
        raise NotImplementedError

    def prepare(self, cfg: Config, model: nn.Module, sampler: BatchSampler, run_dir: Path, device: torch.device,
                progress: bool = True) -> None:
        """Stages before the main one (each resumable, checkpointed under its own folder); none by default."""

    def make_optimizer(self, model: nn.Module, cfg: Config) -> torch.optim.Optimizer:
        raise NotImplementedError

    def make_scheduler(self, optimizer: torch.optim.Optimizer, cfg: Config) -> Any:
        """The learning-rate schedule stepped once per update (None: constant)."""
        return None

    def make_update(self, cfg: Config, model: nn.Module, optimizer: torch.optim.Optimizer,
                    device: torch.device) -> Update:
        raise NotImplementedError

    def param_counts(self, model: nn.Module) -> dict[str, int]:
        """Parameter counts for ``params.json``: ``trainable``, ``total`` and ``transformer_trainable`` /
        ``transformer_total`` (0 for a method without a transformer), plus any per-part counts."""
        return {"trainable": sum(p.numel() for p in model.parameters() if p.requires_grad),
                "total": sum(p.numel() for p in model.parameters()),
                "transformer_trainable": 0, "transformer_total": 0}

    def describe(self, model: nn.Module) -> str:
        """One line printed at the start of training."""
        c = self.param_counts(model)
        parts = ", ".join(f"{k} {v:,}" for k, v in c.items() if k not in ("trainable", "total")
                          and not k.startswith("transformer"))
        head = f"model: {c['trainable']:,} trainable / {c['total']:,} total parameters"
        return head + (f"; {parts}" if parts else "")

    # ------------------------------------------------------------------ evaluation
    def test_prompts(self, model: nn.Module, cfg: Config, ecfg: EvalConfig, fam: TaskFamily,
                     prompts: Mapping[int, Sequence[Episode]], tasks: list[int], rng: np.random.Generator, seed: int,
                     norm: StateNorm, info: RunInfo, target: float | np.ndarray, device: torch.device,
                     policy: Callable[[list[dict[str, np.ndarray]]], Policy]) -> TestPrompts:
        raise NotImplementedError

    def make_policy(self, model: nn.Module, mcfg: ModelConfig, ecfg: EvalConfig,
                    env_prompts: list[dict[str, np.ndarray]], norm: StateNorm, rtg_scale: float,
                    target: float | np.ndarray, max_steps: int, act_dim: int, device: torch.device | str) -> Policy:
        raise NotImplementedError

    def result_extras(self, cfg: Config, ecfg: EvalConfig, per_seed: list[dict[str, Any]]) -> dict[str, Any]:
        """Method-specific keys of the eval file (none by default)."""
        return {}

    def result_label(self, cfg: Config, ecfg: EvalConfig) -> str:
        """The eval file's name (without ``.json``) under ``runs/<name>/eval/``: ``<checkpoint>[_select]
        [_<eval.label>]``; a learner whose evaluation can come from its own online episodes puts ``_own`` in
        place of ``_select`` (beside, not over, the demonstrations' result)."""
        label = f"{ecfg.checkpoint}_select" if ecfg.prompt == "select" else f"{ecfg.checkpoint}"
        if self.evaluates_own(cfg, ecfg) and ecfg.prompt != "select":
            label = f"{ecfg.checkpoint}_own"
        return label + (f"_{ecfg.label}" if ecfg.label else "")

    def evaluates_own(self, cfg: Config, ecfg: EvalConfig) -> bool:
        """Whether ``ecfg`` makes this learner take its test-time prompt / context from its own online episodes
        (Meta-DT's ``eval.metadt_prompt_source=own``, CSRO's ``eval.csro_context=own``); False by default."""
        return False

    def supports_fast(self, policy: Policy) -> bool:
        """Whether ``policy`` ran an exact fast path (``eval.fast``; the eval file's ``timing.fast``)."""
        return False
