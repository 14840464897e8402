"""The decision-transformer learners: Prompt-DT / LPDT (``dt``), Reinformer, EDT and Meta-DT.

They share one model family (:class:`~lpdt.methods.dt.prompt_dt.PromptDT` and its subclasses), one sampler
(:class:`~lpdt.methods.dt.sampler.PromptBatchSampler`, Meta-DT's adds transition histories), one optimiser
(AdamW with the LM side at ``lm_lr`` and the new layers at ``lr``, :func:`make_optimizer`), Prompt-DT's
linear warm-up (:func:`warmup_schedule`) and one update (:func:`train_step`); they differ in the
model class, Meta-DT's world-model stage and complementary prompt, and the evaluation policy.
"""

from __future__ import annotations

import contextlib
import json
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch
from torch import nn

from lpdt.config import Config, EvalConfig, ModelConfig, replace
from lpdt.data.arrays import StateNorm
from lpdt.learners.base import Learner, TestPrompts, TrainingData, Update
from lpdt.methods.dt import fast as fp
from lpdt.methods.dt.edt import PromptEDT, history_lengths
from lpdt.methods.dt.losses import total_loss
from lpdt.methods.dt.policy import DTPolicy, EDTPolicy, ReinformerPolicy, prompt_window
from lpdt.methods.dt.prompt_dt import PromptDT
from lpdt.methods.dt.prompt_selection import draw_candidates, select_prompts
from lpdt.methods.dt.reinformer import PromptReinformer
from lpdt.methods.dt.sampler import PromptBatchSampler
from lpdt.models.attention import attention_fp32
from lpdt.registry import get_learner
from lpdt.utils import bf16_autocast

if TYPE_CHECKING:
    from lpdt.data.storage import Episode
    from lpdt.envs.base import TaskFamily
    from lpdt.envs.rollout import Policy
    from lpdt.runs import RunInfo


# --------------------------------------------------------------------------- shared training primitives

def _no_decay_ids(model: torch.nn.Module) -> set[int]:
    """Parameters that get no weight decay: biases, norm weights (every tensor of < 2 dims) and
    embedding tables (``nn.Embedding``: the timestep embeddings, a kept GPT-2 ``wpe``)."""
    ids = {id(p) for p in model.parameters() if p.ndim < 2}
    for mod in model.modules():
        if isinstance(mod, torch.nn.Embedding):
            ids.add(id(mod.weight))
    return ids


def make_optimizer(model: PromptDT, cfg: Config) -> torch.optim.AdamW:
    """AdamW with the LM side at ``lm_lr`` and every new layer at ``lr`` (both applied), each split
    into a decay and a no-decay group (minGPT / nanoGPT's ``configure_optimizers``).

    Weight decay applies to the matmul weights only — linear and Conv1D weights, the LoRA factors,
    the linear return/state/action embeddings; never to biases, LayerNorm/RMSNorm weights or
    ``nn.Embedding`` tables (:func:`_no_decay_ids`). Every group has ``name`` (``new``/``lm``, the
    lr logged as ``lr_<name>``) and ``decay``. Fused AdamW (one kernel for all parameters) when
    every parameter is on CUDA.
    """
    t = cfg.train
    no_decay = _no_decay_ids(model)
    groups = []
    for name, params, lr in (("new", model.new_parameters(), t.lr),
                             ("lm", model.lm_parameters(), t.lm_lr if t.lm_lr is not None else t.lr)):
        for decay in (True, False):
            ps = [p for p in params if (id(p) not in no_decay) == decay]
            if ps:
                groups.append({"params": ps, "lr": lr, "name": name, "decay": decay,
                               "weight_decay": t.weight_decay if decay else 0.0})
    cuda = all(p.is_cuda for g in groups for p in g["params"])
    return torch.optim.AdamW(groups, lr=t.lr, weight_decay=t.weight_decay, **({"fused": True} if cuda else {}))


def warmup_schedule(optimizer: torch.optim.Optimizer, warmup_steps: int) -> torch.optim.lr_scheduler.LambdaLR:
    """Linear warm-up from 1/warmup to 1 over ``warmup_steps``, then constant (Prompt-DT's)."""
    w = max(1, int(warmup_steps))
    return torch.optim.lr_scheduler.LambdaLR(optimizer, lambda s: min((s + 1) / w, 1.0))


def _autocast(cfg: Config, device: torch.device) -> torch.autocast | None:
    """bf16 autocast where ``train.amp`` resolves to bf16 on ``device`` (the loop passes a run's recorded
    precision as ``bf16`` / ``none``), else None."""
    return bf16_autocast(cfg.train.amp, device.type)


def train_step(
    cfg: Config, fwd: Any, batch: dict[str, torch.Tensor], optimizer: torch.optim.Optimizer,
    trainable: list[torch.nn.Parameter], device: torch.device,
) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """One optimiser step on ``batch`` (forward under ``train.amp`` and ``train.amp_attention``, loss, backward,
    clipping, AdamW).

    ``fwd`` is the model or its ``torch.compile`` wrapper. Returns the loss parts and the gradient
    norm as detached 0-d tensors: nothing here waits for the device (the caller converts them when
    it logs). The learning-rate schedule is the caller's.
    """
    ctx = _autocast(cfg, device)
    with ctx if ctx is not None else contextlib.nullcontext(), attention_fp32(cfg.train.amp_attention == "fp32"):
        out = fwd(batch)
    out = {k: v.float() for k, v in out.items()}  # the loss in float32 (autocast: bf16 outputs)
    loss, parts = total_loss(out, batch, cfg.model, as_tensors=True)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    gnorm = torch.nn.utils.clip_grad_norm_(trainable, cfg.train.grad_clip)
    optimizer.step()
    return parts, gnorm.detach()


PAPER_TRANSFORMER_PARAMS = {"Prompt-DT": 595_072, "LPDT (GPT-2, LoRA r=16)": 912_384}
"""Trainable transformer parameters of the paper's two architectures (Table 7: 0.60M, 0.91M)."""


def param_counts(model: PromptDT) -> dict[str, int]:
    """Trainable / total parameters of the model and of its transformer backbone, and of the new layers."""
    counts = model.backbone.param_counts()
    return {
        "transformer_trainable": int(counts["trainable"]), "transformer_total": int(counts["total"]),
        "trainable": sum(p.numel() for p in model.parameters() if p.requires_grad),
        "total": sum(p.numel() for p in model.parameters()),
        "new_layers": sum(p.numel() for p in model.new_parameters()),
    }


def describe_params(model: PromptDT) -> str:
    """Trainable / total parameter counts, with the transformer's beside the paper's Table 7."""
    c = param_counts(model)
    paper = ", ".join(f"{k} {v:,}" for k, v in PAPER_TRANSFORMER_PARAMS.items())
    return (
        f"model: {c['trainable']:,} trainable / {c['total']:,} total parameters; transformer "
        f"{c['transformer_trainable']:,} trainable / {c['transformer_total']:,} (paper's Table 7: {paper}); "
        f"new layers {c['new_layers']:,}"
    )


# --------------------------------------------------------------------------- the prompt's form

def resolve_prompt_form(m: ModelConfig) -> tuple[str, str]:
    """``(prompt_rtg, prompt_window)`` of a model config, ``auto`` replaced by the reference code's choice.

    ======================================  ===========  ==========  ===============================
    method                                  prompt_rtg   window      reference
    ======================================  ===========  ==========  ===============================
    Prompt-DT (scratch backbone, ``dt``)    episode      end         mxu34/prompt-dt ``get_prompt``
    Meta-DT (``metadt``)                    episode      (its own)   NJU-RL/Meta-DT ``meta_dt/dataset.py``
    everything else (LPDT, random-init,     window       random      panxulab/LPDT ``utils.get_prompt``
    Prompt-Rein, EDT)
    ======================================  ===========  ==========  ===============================
    """
    ref = get_learner(m).reference_prompt_form(m)
    return (ref[0] if m.prompt_rtg == "auto" else m.prompt_rtg,
            ref[1] if m.prompt_window == "auto" else m.prompt_window)



# --------------------------------------------------------------------------- the learners

class DTLearner(Learner):
    """Prompt-DT and every LPDT variant (tokens R, s, a; action read at the state token)."""

    variant = "dt"
    model_cls: type[PromptDT] = PromptDT
    label_suffix = ""
    scratch_prompt_form: tuple[str, str] = ("episode", "end")
    """The prompt's (return-to-go, window) on a scratch backbone: Prompt-DT's (mxu34/prompt-dt ``get_prompt``);
    every other DT learner and every pre-trained backbone takes LPDT's ``("window", "random")``."""
    baseline = True
    """Whether a scratch-backbone run of this learner with learned prompt embeddings is the report's Prompt-DT."""

    def reference_prompt_form(self, m: ModelConfig) -> tuple[str, str]:
        """The reference code's ``(prompt_rtg, prompt_window)`` for ``auto`` (:func:`resolve_prompt_form`)."""
        return self.scratch_prompt_form if m.backbone.kind == "scratch" else ("window", "random")

    def is_baseline(self, cfg: Config) -> bool:
        """Prompt-DT: a scratch backbone, this learner (not a subclass's variant), learned prompt embeddings."""
        return self.baseline and cfg.model.backbone.kind == "scratch" and cfg.model.prompt_embed == "learned"

    def run_tag(self, cfg: Config) -> str:
        bb = cfg.model.backbone
        model = "pdt" if bb.kind == "scratch" else f"lpdt-{bb.lm.split('/')[-1]}-{bb.init}-{bb.finetune}"
        if self.variant != "dt":
            model += f"-{self.variant}"
        if cfg.model.prompt_embed == "text":
            model += "-textemb"
        return f"{model}_{cfg.model.reg}"

    def cost_key(self, cfg: Config) -> str | None:
        """The backbone: a DT-family step costs what its backbone costs (Prompt-Rein as Prompt-DT on one GPT)."""
        bb = cfg.model.backbone
        keys = ("kind", "n_layer", "n_head", "hidden", "lm", "n_layers_keep", "init", "finetune", "lora_r")
        return json.dumps({k: getattr(bb, k) for k in keys}, sort_keys=True, default=str)

    def resolve(self, cfg: Config) -> Config:
        """``model.backbone.init_seed=None`` -> the training seed, and ``model.prompt_rtg`` /
        ``model.prompt_window`` ``auto`` -> the method's reference choice (:func:`resolve_prompt_form`)."""
        changes: dict[str, object] = {}
        if cfg.model.backbone.init_seed is None:
            changes["model.backbone.init_seed"] = cfg.train.seed
        rtg, window = resolve_prompt_form(cfg.model)
        if (rtg, window) != (cfg.model.prompt_rtg, cfg.model.prompt_window):
            changes.update({"model.prompt_rtg": rtg, "model.prompt_window": window})
        return replace(cfg, **changes) if changes else cfg

    def label(self, cfg: Config) -> str:
        """``prompt-dt``, ``prompt-rein-classifier``, ``lpdt-<lm>-<finetune>-<reg>[-rein]``, ``random-init-...``."""
        m, bb = cfg.model, cfg.model.backbone
        if bb.kind == "scratch":
            label = f"prompt{self.label_suffix or '-dt'}" + ("" if m.reg == "none" else f"-{m.reg}")
        else:
            lm = bb.lm.rstrip("/").split("/")[-1].removesuffix(".gguf")
            head = "lpdt" if bb.init == "pretrained" else "random-init"
            label = f"{head}-{lm}-{bb.finetune}-{m.reg}{self.label_suffix}"
        return label + ("-textemb" if m.prompt_embed == "text" else "")

    # ------------------------------------------------------------------ training
    def sampler_kind(self, cfg: Config) -> tuple[type[PromptBatchSampler], dict[str, Any]]:
        return PromptBatchSampler, {}

    def make_sampler(self, cfg: Config, data: TrainingData) -> PromptBatchSampler:
        fam = data.family
        p_rtg, p_win = resolve_prompt_form(cfg.model)
        kind, extra = self.sampler_kind(cfg)
        return kind(
            data.episodes, data.prompts, data.tasks, context_len=cfg.model.context_len,
            prompt_len=cfg.model.prompt_len, batch_per_task=cfg.train.batch_per_task, rtg_scale=fam.rtg_scale,
            norm=data.norm, max_timestep=fam.max_episode_steps, second_prompt=cfg.model.reg == "infonce",
            prompt_rtg=p_rtg, prompt_window=p_win, seed=cfg.train.seed, **extra,
        )

    def build_model(self, cfg: Config, info: RunInfo) -> PromptDT:
        """Freshly initialised: the new layers draw from the training seed; the backbone from
        ``model.backbone.init_seed`` (None: the training seed too)."""
        cfg = self.resolve(cfg)
        torch.manual_seed(cfg.train.seed)
        high = torch.tensor(info.action_high)
        low = -high if info.action_low is None else torch.tensor(info.action_low)
        return self.model_cls(
            cfg.model, info.obs_dim, info.act_dim, info.max_timestep, len(info.train_tasks),
            action_high=high, action_low=low,
        )

    def make_optimizer(self, model: nn.Module, cfg: Config) -> torch.optim.Optimizer:
        return make_optimizer(model, cfg)  # type: ignore[arg-type]

    def make_scheduler(self, optimizer: torch.optim.Optimizer, cfg: Config) -> Any:
        return warmup_schedule(optimizer, cfg.train.warmup_steps)

    def make_update(self, cfg: Config, model: nn.Module, optimizer: torch.optim.Optimizer,
                    device: torch.device) -> Update:
        fwd = torch.compile(model) if cfg.train.compile else model
        trainable = [p for p in model.parameters() if p.requires_grad]
        return lambda batch: train_step(cfg, fwd, batch, optimizer, trainable, device)

    def param_counts(self, model: nn.Module) -> dict[str, int]:
        return param_counts(model)  # type: ignore[arg-type]

    def describe(self, model: nn.Module) -> str:
        return describe_params(model)  # type: ignore[arg-type]

    # ------------------------------------------------------------------ evaluation
    def test_prompts(self, model: nn.Module, cfg: Config, ecfg: EvalConfig, fam: TaskFamily,
                     prompts: Mapping[int, Sequence[Episode]], tasks: list[int], rng: np.random.Generator, seed: int,
                     norm: StateNorm, info: RunInfo, target: float | np.ndarray, device: torch.device,
                     policy: Callable[[list[dict[str, np.ndarray]]], Policy]) -> TestPrompts:
        """``eval.prompt=random``: one random prompt episode per test task and a window of it (the run's
        prompt form), shared by the task's episodes; ``select``: the best of several candidates by online
        return (paper Table 7, ``eval/prompt_selection.py``)."""
        p_rtg, p_win = resolve_prompt_form(cfg.model)  # the run's prompt form, as its sampler drew it
        if ecfg.prompt == "select":
            cands = {t: draw_candidates(prompts[t], ecfg.select_candidates, cfg.model.prompt_len, rng, p_rtg, p_win)
                     for t in tasks}
            sel = select_prompts(fam, tasks, cands, policy, ecfg.select_episodes, seed)
            return TestPrompts(sel.chosen, sel.online_episodes,
                               extra={"selected": sel.index, "candidate_scores": sel.scores})
        windows = {t: prompt_window(prompts[t][int(rng.integers(len(prompts[t])))], cfg.model.prompt_len, rng,
                                    p_rtg, p_win)
                   for t in tasks}
        return TestPrompts(windows)

    policy_cls: type[DTPolicy] = DTPolicy
    """The evaluation policy, and its exact KV-cached twin (``fast.py``) for ``eval.fast``."""
    fast_policy_cls: type[DTPolicy] = fp.FastDTPolicy

    def policy_kwargs(self, mcfg: ModelConfig, ecfg: EvalConfig) -> dict[str, Any]:
        """The policy's own keyword arguments beside :class:`DTPolicy`'s (none for Prompt-DT / LPDT)."""
        return {}

    def make_policy(self, model: nn.Module, mcfg: ModelConfig, ecfg: EvalConfig,
                    env_prompts: list[dict[str, np.ndarray]], norm: StateNorm, rtg_scale: float,
                    target: float | np.ndarray, max_steps: int, act_dim: int, device: torch.device | str) -> Policy:
        args = (model, env_prompts, norm, rtg_scale, target, mcfg.context_len, max_steps, act_dim, device)
        cls = self.fast_policy_cls if ecfg.fast and fp.supports_fast(model) else self.policy_cls
        return cls(*args, **self.policy_kwargs(mcfg, ecfg))

    def result_extras(self, cfg: Config, ecfg: EvalConfig, per_seed: list[dict[str, Any]]) -> dict[str, Any]:
        return {"rein_inference": ecfg.rein_inference} if self.variant != "dt" else {}

    def supports_fast(self, policy: Policy) -> bool:
        return fp.is_fast(policy)


class ReinformerLearner(DTLearner):
    """Prompt-Reinformer / LPDT-Rein: tokens s, R, a; the return is predicted at the state token."""

    variant = "reinformer"
    model_cls = PromptReinformer
    label_suffix = "-rein"
    scratch_prompt_form = ("window", "random")
    baseline = False

    policy_cls = ReinformerPolicy
    fast_policy_cls = fp.FastReinformerPolicy

    def policy_kwargs(self, mcfg: ModelConfig, ecfg: EvalConfig) -> dict[str, Any]:
        """The return the action is conditioned on (``eval.rein_inference``)."""
        return {"rein_inference": ecfg.rein_inference}


class EDTLearner(ReinformerLearner):
    """Elastic DT: Reinformer's tokens and heads, plus a search over history lengths at inference."""

    variant = "edt"
    model_cls = PromptEDT
    label_suffix = "-edt"
    scratch_prompt_form = ("window", "random")
    baseline = False

    policy_cls = EDTPolicy
    fast_policy_cls = fp.FastEDTPolicy

    def policy_kwargs(self, mcfg: ModelConfig, ecfg: EvalConfig) -> dict[str, Any]:
        """Reinformer's, and the searched history lengths (``eval.edt_lengths``, ``eval.edt_length_step``)."""
        lengths = history_lengths(mcfg.context_len, ecfg.edt_lengths, ecfg.edt_length_step)
        return {**super().policy_kwargs(mcfg, ecfg), "lengths": lengths}
