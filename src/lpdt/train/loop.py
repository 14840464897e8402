"""The training loop shared by every method (DESIGN §5).

``train(cfg)`` loads the training tasks' data, builds the model, and runs
AdamW with two learning rates (language-model side at ``lm_lr``, new layers
at ``lr``), each with a decay and a no-decay group (:func:`make_optimizer`; fused
on CUDA), linear warm-up, gradient-norm clipping and periodic atomic
checkpoints. One step (:func:`train_step`) never waits for the device; the loss
and gradient norm are read back only when a metrics line is written.
``train(cfg, resume=True)`` continues a stopped run from its last checkpoint
and, with the restored RNG states, reproduces the loss curve that the
uninterrupted run would have had.
"""

from __future__ import annotations

import contextlib
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
import yaml
from tqdm.auto import tqdm

from lpdt.config import LEGACY_VALUES, Config, config_from_dict, replace, resolve_prompt_form, saved_run_config, to_dict
from lpdt.data.sampler import PromptBatchSampler, StateNorm
from lpdt.data.storage import check_task_params, load_episodes, load_prompts
from lpdt.envs import family_from_config
from lpdt.errors import ConfigError, DataError, MissingDependency
from lpdt.models.edt import PromptEDT
from lpdt.models.metadt import MetaDT
from lpdt.models.prompt_dt import PromptDT
from lpdt.models.reinformer import PromptReinformer
from lpdt.train.checkpoint import (
    find_checkpoint,
    load_model_state,
    load_training_state,
    remove_stale_tmp,
    save_checkpoint,
)
from lpdt.train.losses import total_loss
from lpdt.utils import atomic_write_json, atomic_write_text, resolve_device, seed_everything


@dataclass
class RunInfo:
    """Data-dependent facts a run needs to rebuild its model and act (stored in run.json)."""

    family: str
    obs_dim: int
    act_dim: int
    max_timestep: int
    train_tasks: list[int]
    rtg_scale: float
    action_high: list[float]
    norm: dict[str, list[float]]
    action_low: list[float] | None = None
    """None (run.json of older versions): ``-action_high``."""
    task_params: dict[str, dict[str, Any]] = field(default_factory=dict)
    """Task id (str) -> parameters of every task of the family at training time (empty in old runs)."""
    tasks_file: dict[str, str] | None = None
    """``{"path", "sha256"}`` of the task-parameter file (``family_tasks``), None for seeded tasks."""

    def to_json(self) -> dict[str, Any]:
        return dict(self.__dict__)


#: keys that do not change what a run learns: left out of the config hash of default run names
_NAME_HASH_SKIP = ("name", "runs_dir", "device", "collect", "eval", "train.seed", "train.steps", "train.log_every",
                   "train.ckpt_every", "train.tensorboard", "train.wandb", "train.wandb_project", "train.eval_every")


def config_hash(cfg: Config, length: int = 6) -> str:
    """A short hash of everything in ``cfg`` that shapes training, except the training seed.

    Runs that differ only in their seed share it (so seeds group into one cell); any other
    difference (``train.lr``, a LoRA rank, the data ratio ...) gives another hash. ``train.steps``
    is left out so that a longer budget continues the same run.
    """
    import hashlib

    d = to_dict(cfg)
    for key, legacy in LEGACY_VALUES.items():  # an option at the value runs had before it existed: old names
        section, name = key.split(".")
        if d[section].get(name) == legacy:
            d[section].pop(name)
    if cfg.model.variant != "metadt":  # Meta-DT's options shape only Meta-DT runs (older runs keep their names)
        d["model"].pop("metadt", None)
    for key in _NAME_HASH_SKIP:
        node, *rest = key.split(".")
        if rest:
            d.get(node, {}).pop(rest[0], None)
        else:
            d.pop(node, None)
    blob = json.dumps(d, sort_keys=True, default=str)
    return hashlib.sha256(blob.encode()).hexdigest()[:length]


def run_name(cfg: Config) -> str:
    """A readable default run name: family, backbone, regulariser, data, config hash, seed.

    The hash (:func:`config_hash`) makes names unique per config: two runs that differ only in
    ``train.lr`` get two folders instead of colliding.
    """
    if cfg.name:
        return cfg.name
    bb = cfg.model.backbone
    model = "pdt" if bb.kind == "scratch" else f"lpdt-{bb.lm.split('/')[-1]}-{bb.init}-{bb.finetune}"
    if cfg.model.variant != "dt":
        model += f"-{cfg.model.variant}"
    if cfg.model.prompt_embed == "text":
        model += "-textemb"
    t = cfg.train
    fam = cfg.family.replace("/", "-")
    return f"{fam}_{model}_{cfg.model.reg}_{t.quality}-r{t.ratio}_{config_hash(cfg)}_s{t.seed}"


def resolve_seeds(cfg: Config) -> Config:
    """The config a run stores: ``model.backbone.init_seed=None`` -> the training seed, and
    ``model.prompt_rtg`` / ``model.prompt_window`` ``auto`` -> the method's reference choice
    (:func:`lpdt.config.resolve_prompt_form`)."""
    changes: dict[str, object] = {}
    if cfg.model.backbone.init_seed is None:
        changes["model.backbone.init_seed"] = cfg.train.seed
    rtg, window = resolve_prompt_form(cfg.model)
    if (rtg, window) != (cfg.model.prompt_rtg, cfg.model.prompt_window):
        changes.update({"model.prompt_rtg": rtg, "model.prompt_window": window})
    return replace(cfg, **changes) if changes else cfg


def build_model(cfg: Config, info: RunInfo) -> PromptDT:
    """The model of a run (``model.variant``: dt, reinformer, edt), freshly initialised under the training seed.

    The new layers draw from the training seed; the backbone from ``model.backbone.init_seed``
    (None: the training seed too).
    """
    cfg = resolve_seeds(cfg)
    torch.manual_seed(cfg.train.seed)
    cls = {"dt": PromptDT, "reinformer": PromptReinformer, "edt": PromptEDT, "metadt": MetaDT}[cfg.model.variant]
    high = torch.tensor(info.action_high)
    low = -high if info.action_low is None else torch.tensor(info.action_low)
    return cls(
        cfg.model, info.obs_dim, info.act_dim, info.max_timestep, len(info.train_tasks),
        action_high=high, action_low=low,
    )


PAPER_TRANSFORMER_PARAMS = {"Prompt-DT": 595_072, "LPDT (GPT-2, LoRA r=16)": 912_384}
"""Trainable transformer parameters of the paper's two architectures (Table 7: 0.60M, 0.91M)."""


def describe_params(model: PromptDT) -> str:
    """Trainable / total parameter counts, with the transformer's beside the paper's Table 7."""
    c = param_counts(model)
    paper = ", ".join(f"{k} {v:,}" for k, v in PAPER_TRANSFORMER_PARAMS.items())
    return (
        f"model: {c['trainable']:,} trainable / {c['total']:,} total parameters; transformer "
        f"{c['transformer_trainable']:,} trainable / {c['transformer_total']:,} (paper's Table 7: {paper}); "
        f"new layers {c['new_layers']:,}"
    )


def param_counts(model: PromptDT) -> dict[str, int]:
    """Trainable / total parameters of the model and of its transformer backbone, and of the new layers."""
    counts = model.backbone.param_counts()
    return {
        "transformer_trainable": int(counts["trainable"]), "transformer_total": int(counts["total"]),
        "trainable": sum(p.numel() for p in model.parameters() if p.requires_grad),
        "total": sum(p.numel() for p in model.parameters()),
        "new_layers": sum(p.numel() for p in model.new_parameters()),
    }


def write_params(run_dir: str | Path, model: PromptDT, device: torch.device | str | None = None) -> Path:
    """Write ``run_dir/params.json``: :func:`param_counts` and the training device (the compute table's input)."""
    from lpdt.utils import device_name

    path = Path(run_dir) / "params.json"
    rec: dict[str, Any] = dict(param_counts(model))
    if device is not None:
        rec["device"] = device_name(device)
    atomic_write_json(path, rec)
    return path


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


def make_sampler(cfg: Config) -> tuple[PromptBatchSampler, RunInfo]:
    """Load the training tasks' data and build the batch sampler."""
    fam = family_from_config(cfg)
    tasks = fam.train_tasks
    check_task_params(cfg.data_dir, fam)
    episodes = load_episodes(cfg.data_dir, fam, cfg.train.quality, tasks, cfg.train.ratio)
    prompts = load_prompts(cfg.data_dir, fam, tasks)
    some = next(iter(episodes.values()))[0]
    if some.observations.shape[1] != fam.obs_dim or some.actions.shape[1] != fam.act_dim:
        raise DataError(
            f"dataset dims (obs {some.observations.shape[1]}, act {some.actions.shape[1]}) differ from family "
            f"{fam.name!r} (obs {fam.obs_dim}, act {fam.act_dim}); re-collect it with `lpdt collect family={fam.name}`"
        )
    norm = StateNorm.from_episodes(episodes)  # training tasks only
    p_rtg, p_win = resolve_prompt_form(cfg.model)
    kind, extra = PromptBatchSampler, {}
    if cfg.model.variant == "metadt":  # + transition histories and the complementary prompt
        from lpdt.data.metadt_sampler import MetaDTSampler, metadt_sampler_args

        kind, extra = MetaDTSampler, metadt_sampler_args(cfg)
    sampler = kind(
        episodes, prompts, tasks, context_len=cfg.model.context_len, prompt_len=cfg.model.prompt_len,
        batch_per_task=cfg.train.batch_per_task, rtg_scale=fam.rtg_scale, norm=norm,
        max_timestep=fam.max_episode_steps, second_prompt=cfg.model.reg == "infonce", prompt_rtg=p_rtg,
        prompt_window=p_win, seed=cfg.train.seed, **extra,
    )
    low, high = fam.action_bounds()
    info = RunInfo(
        family=fam.name, obs_dim=fam.obs_dim, act_dim=fam.act_dim, max_timestep=fam.max_episode_steps,
        train_tasks=list(tasks), rtg_scale=fam.rtg_scale, action_high=[float(x) for x in high],
        norm=norm.to_dict(), action_low=[float(x) for x in low],
        task_params={str(t): fam.task_params(t) for t in fam.all_tasks}, tasks_file=fam.tasks_source(),
    )
    return sampler, info


def _autocast(cfg: Config, device: torch.device) -> torch.autocast | None:
    use = cfg.train.amp == "bf16" or (cfg.train.amp == "auto" and device.type == "cuda")
    return torch.autocast(device.type, dtype=torch.bfloat16) if use else None


def resume_config(run_dir: str | Path, overrides: list[str] | None = None) -> Config:
    """The saved config of a run, with command-line overrides (e.g. a longer ``train.steps``)."""
    from lpdt.config import make_config

    path = Path(run_dir) / "config.yaml"
    if not path.is_file():
        raise DataError(f"cannot resume {str(run_dir)!r}: it has no config.yaml (was it ever started?)")
    saved = saved_run_config(yaml.safe_load(path.read_text()) or {})
    cfg = make_config(base=saved, overrides=overrides)
    return config_from_dict({**to_dict(cfg), "name": Path(run_dir).name, "runs_dir": str(Path(run_dir).parent)})


def train(cfg: Config, resume: bool = False, progress: bool = True) -> Path:
    """Train (or, with ``resume``, continue) a run; returns its folder ``runs_dir/<name>``.

    To resume, pass the run's own config (:func:`resume_config`).
    """
    return fit(cfg, resume, progress)[0]


def fit(cfg: Config, resume: bool = False, progress: bool = True) -> tuple[Path, PromptDT]:
    """:func:`train`, also returning the trained model as it is in memory (in training mode)."""
    run_dir = Path(cfg.runs_dir) / run_name(cfg)
    if resume:
        if not (run_dir / "config.yaml").is_file():
            raise DataError(f"cannot resume {str(run_dir)!r}: it has no config.yaml (was it ever started?)")
    elif any((run_dir / sub / "checkpoints" / "last.json").is_file() for sub in (".", "worldmodel")):
        raise ConfigError(
            f"run {str(run_dir)!r} already has checkpoints; continue it with `lpdt train --resume {run_dir}` "
            "or choose another name=..."
        )
    cfg = resolve_seeds(cfg)
    seed_everything(cfg.train.seed)
    device = resolve_device(cfg.device)
    sampler, info = make_sampler(cfg)
    model = build_model(cfg, info).to(device)
    print(describe_params(model))
    optimizer = make_optimizer(model, cfg)
    scheduler = warmup_schedule(optimizer, cfg.train.warmup_steps)
    start = 0
    remove_stale_tmp(run_dir)
    if resume and (run_dir / "checkpoints" / "last.json").is_file():
        ckpt = find_checkpoint(run_dir, "last")
        load_model_state(model, ckpt)
        meta = load_training_state(ckpt, optimizer, scheduler, device)
        sampler.set_rng_state(meta["sampler_rng"])
        start = int(meta["step"])
        print(f"resuming {run_dir} from step {start}")
    # metrics past the restart point (a crash after the last checkpoint, or before the first
    # one) would be logged twice; a torn last line (killed mid-write) is dropped too
    _truncate_metrics(run_dir / "metrics.jsonl", start)
    run_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(run_dir / "config.yaml", yaml.safe_dump(to_dict(cfg), sort_keys=False))
    atomic_write_json(run_dir / "run.json", info.to_json())
    write_params(run_dir, model, device)
    if cfg.model.variant == "metadt":  # Meta-DT's world-model stage first (train/worldmodel.py)
        from lpdt.train.worldmodel import prepare_metadt

        prepare_metadt(cfg, model, sampler, run_dir, device, progress)
    train_steps(cfg, model, sampler, optimizer, scheduler, run_dir, start, device, progress, info)
    return run_dir, model


def read_metrics(path: str | Path) -> list[dict[str, Any]]:
    """The records of a ``metrics.jsonl``; a torn or garbled line (a kill mid-write) is skipped."""
    out = []
    p = Path(path)
    if not p.is_file():
        return out
    for ln in p.read_text().splitlines():
        try:
            rec = json.loads(ln)
        except json.JSONDecodeError:
            continue
        if isinstance(rec, dict) and isinstance(rec.get("step"), int):
            out.append(rec)
    return out


def _truncate_metrics(path: Path, step: int) -> None:
    """Keep only the well-formed metric lines of steps ``<= step`` (none when ``step`` is 0)."""
    if path.is_file():
        keep = [rec for rec in read_metrics(path) if rec["step"] <= step]
        atomic_write_text(path, "".join(json.dumps(rec) + "\n" for rec in keep))


def train_steps(
    cfg: Config, model: PromptDT, sampler: PromptBatchSampler, optimizer: torch.optim.Optimizer,
    scheduler: Any, run_dir: Path, start: int, device: torch.device, progress: bool = True,
    info: RunInfo | None = None,
) -> None:
    """Steps ``start+1 .. cfg.train.steps`` with logging, checkpoints and (``eval_every``) eval curves."""
    t = cfg.train
    writer = _tensorboard(run_dir) if t.tensorboard else None
    wb = _wandb(cfg, run_dir) if t.wandb else None
    curve = _CurveEval(cfg, info, device) if t.eval_every and info is not None else None
    fwd = torch.compile(model) if t.compile else model
    model.train()
    bar = tqdm(total=t.steps, initial=start, desc="train", unit="step", disable=not progress, dynamic_ncols=True)
    tic, window = time.perf_counter(), []

    def log_record(rec: dict[str, Any]) -> None:
        log.write(json.dumps(rec) + "\n")
        log.flush()
        scalars = {k: v for k, v in rec.items() if k != "step" and isinstance(v, (int, float))}
        if writer is not None:
            for k, v in scalars.items():
                writer.add_scalar(k, v, rec["step"])
        if wb is not None:
            wb.log(scalars, step=rec["step"])

    trainable = [p for p in model.parameters() if p.requires_grad]
    with open(run_dir / "metrics.jsonl", "a") as log:
        for step in range(start + 1, t.steps + 1):
            batch = sampler.sample_torch(device)
            parts, gnorm = train_step(cfg, fwd, batch, optimizer, trainable, device)
            scheduler.step()
            window.append(parts["loss"])
            bar.update(1)
            if step % t.log_every == 0 or step == t.steps:  # the only host <-> device syncs of a step
                rate = len(window) / max(time.perf_counter() - tic, 1e-9)
                log_record({"step": step, **{k: float(v) for k, v in parts.items()}, "grad_norm": float(gnorm),
                            "steps_per_s": rate, **{f"lr_{g['name']}": g["lr"] for g in optimizer.param_groups}})
                bar.set_postfix(loss=f"{float(torch.stack(window).mean()):.4f}", refresh=False)
                tic, window = time.perf_counter(), []
            if curve is not None and (step % t.eval_every == 0 or step == t.steps):
                log_record(curve(model, step))
                tic = time.perf_counter()  # the evaluation's time is not training throughput
            if step % t.ckpt_every == 0 or step == t.steps:
                save_checkpoint(
                    run_dir, step, model, optimizer, scheduler, extra={"sampler_rng": sampler.rng_state()}
                )
    bar.close()
    if writer is not None:
        writer.close()
    if wb is not None:
        wb.finish()


def train_step(
    cfg: Config, fwd: Any, batch: dict[str, torch.Tensor], optimizer: torch.optim.Optimizer,
    trainable: list[torch.nn.Parameter], device: torch.device,
) -> tuple[dict[str, torch.Tensor], torch.Tensor]:
    """One optimiser step on ``batch`` (forward under ``train.amp``, loss, backward, clipping, AdamW).

    ``fwd`` is the model or its ``torch.compile`` wrapper. Returns the loss parts and the gradient
    norm as detached 0-d tensors: nothing here waits for the device (the caller converts them when
    it logs). The learning-rate schedule is the caller's.
    """
    ctx = _autocast(cfg, device)
    with ctx if ctx is not None else contextlib.nullcontext():
        out = fwd(batch)
    out = {k: v.float() for k, v in out.items()}  # the loss in float32 (autocast: bf16 outputs)
    loss, parts = total_loss(out, batch, cfg.model, as_tensors=True)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    gnorm = torch.nn.utils.clip_grad_norm_(trainable, cfg.train.grad_clip)
    optimizer.step()
    return parts, gnorm.detach()


class _CurveEval:
    """Cheap evaluation on the test tasks during training (``train.eval_every``): Figure 3's curves.

    ``eval.curve_episodes`` episodes per test task under the first of ``eval.seeds``, random
    prompts, batched. It draws from its own seeded generators only, so the training loss curve
    is the same with and without it.
    """

    def __init__(self, cfg: Config, info: RunInfo, device: torch.device) -> None:
        self.cfg, self.info, self.device = cfg, info, device
        self.ecfg = replace(cfg.eval, episodes=cfg.eval.curve_episodes, seeds=(cfg.eval.seeds[0],),
                            prompt="random")

    def __call__(self, model: PromptDT, step: int) -> dict[str, Any]:
        from lpdt.eval.evaluate import evaluate_model  # eval imports this module

        tic = time.perf_counter()
        model.eval()
        try:
            res = evaluate_model(model, self.cfg, self.info, self.ecfg, device=self.device)
        finally:
            model.train()
        per_task = res["seeds"][0]["per_task"]
        return {"step": step, "eval_return": res["mean"], "eval_per_task": per_task,
                "eval_episodes": self.ecfg.episodes, "eval_seed": self.ecfg.seeds[0],
                "eval_target": res["target"], "eval_s": time.perf_counter() - tic}


def _wandb(cfg: Config, run_dir: Path) -> Any:
    """A W&B run logging under ``run_dir`` (offline by default), the resolved config as hyperparameters."""
    try:
        import wandb
    except ImportError as e:
        raise MissingDependency("train.wandb=true needs Weights & Biases: pip install 'lpdt[wandb]'") from e
    import hashlib

    run_id = hashlib.sha256(str(run_dir.resolve()).encode()).hexdigest()[:16]  # same run folder -> same W&B run
    return wandb.init(project=cfg.train.wandb_project, name=run_dir.name, id=run_id, config=to_dict(cfg),
                      dir=str(run_dir), mode=cfg.train.wandb_mode, resume="allow")


def _tensorboard(run_dir: Path) -> Any:
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError as e:
        raise MissingDependency("train.tensorboard=true needs TensorBoard: pip install 'lpdt[viz]'") from e
    return SummaryWriter(str(run_dir / "tb"))


def load_run(
    run_dir: str | Path, checkpoint: str | int = "last", device: str = "cpu"
) -> tuple[PromptDT, Config, RunInfo]:
    """Rebuild a trained model exactly from its run folder."""
    run_dir = Path(run_dir)
    if not (run_dir / "config.yaml").is_file() or not (run_dir / "run.json").is_file():
        raise DataError(
            f"{str(run_dir)!r} is not an lpdt run folder (no config.yaml/run.json); train one with `lpdt train`"
        )
    cfg = config_from_dict(saved_run_config(yaml.safe_load((run_dir / "config.yaml").read_text()) or {}))
    info = RunInfo(**json.loads((run_dir / "run.json").read_text()))
    model = build_model(cfg, info)
    load_model_state(model, find_checkpoint(run_dir, checkpoint))
    return model.to(device).eval(), cfg, info
