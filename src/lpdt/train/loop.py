"""The training loop shared by every method (docs/design.md, §2).

``train(cfg)`` loads the training tasks' data and asks the run's learner (``model.variant`` ->
:class:`~lpdt.learners.base.Learner`, ``lpdt/learners/``) for its sampler, model, optimiser, schedule,
stages and update step; the loop itself is the same for all: the learner's stages before the main one
(Meta-DT's world model, CORRO's encoder), then the updates with logging, periodic atomic checkpoints
and evaluation curves. For the sequence models (``methods/dt/learner.py``) that is AdamW with two learning rates
(language-model side at ``lm_lr``, new layers at ``lr``), each with a decay and a no-decay group (fused on
CUDA), linear warm-up and gradient-norm clipping. One step never waits for the device; the loss and
gradient norm are read back only when a metrics line is written. ``train(cfg, resume=True)`` continues a
stopped run from its last checkpoint and, with the restored RNG states, reproduces the loss curve that
the uninterrupted run would have had. The run folder's layout and readers are ``lpdt/runs.py``.
"""

from __future__ import annotations

import contextlib
import json
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import torch
from torch import nn
from tqdm.auto import tqdm

from lpdt import runs
from lpdt.config import Config, config_from_dict, make_config, replace, saved_run_config, to_dict
from lpdt.data.arrays import StateNorm
from lpdt.data.storage import check_task_params, episodes_digest, load_episodes, load_prompts
from lpdt.envs import family_from_config
from lpdt.errors import ConfigError, DataError, MissingDependency, RunBusy
from lpdt.eval.evaluate import evaluate_model
from lpdt.learners.base import BatchSampler, TrainingData
from lpdt.registry import get_learner
from lpdt.runs import RunInfo, read_metrics, resume_keys, resume_may_change, run_name
from lpdt.runs.checkpoint import (
    checkpoint_step,
    find_checkpoint,
    load_model_state,
    load_training_state,
    remove_stale_tmp,
    save_checkpoint,
    saved_steps,
)
from lpdt.utils import (
    LockHeld,
    atomic_write_json,
    atomic_write_text,
    device_name,
    exclusive_lock,
    resolve_amp,
    resolve_device,
    seed_everything,
)


def resolve_seeds(cfg: Config) -> Config:
    """The config a run stores: its learner's :meth:`~lpdt.learners.base.Learner.resolve` (for the sequence
    models: ``model.backbone.init_seed=None`` -> the training seed, ``model.prompt_rtg`` / ``model.prompt_window``
    ``auto`` -> the method's reference choice)."""
    return get_learner(cfg).resolve(cfg)


def build_model(cfg: Config, info: RunInfo) -> nn.Module:
    """The model of a run, freshly initialised under the training seed (its learner's ``build_model``)."""
    return get_learner(cfg).build_model(cfg, info)


def write_params(run_dir: str | Path, counts: dict[str, int], device: torch.device | str | None = None) -> Path:
    """Write ``run_dir/params.json``: a learner's parameter counts and the training device (the compute table's
    input)."""
    path = Path(run_dir) / runs.PARAMS_FILE
    rec: dict[str, Any] = dict(counts)
    if device is not None:
        rec["device"] = device_name(device)
    atomic_write_json(path, rec)
    return path


def make_optimizer(model: nn.Module, cfg: Config) -> torch.optim.Optimizer:
    """The run's optimiser (its learner's; for the sequence models :func:`lpdt.methods.dt.learner.make_optimizer`)."""
    return get_learner(cfg).make_optimizer(model, cfg)


def load_training_data(cfg: Config) -> TrainingData:
    """The training tasks' episodes (``train.quality``, ``train.ratio``) and prompts, checked against the family
    (less the ``train.holdout`` tasks kept for model selection)."""
    fam = family_from_config(cfg)
    tasks = fam.training_tasks(cfg.train.holdout)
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
    return TrainingData(fam, tasks, episodes, prompts, norm)


def make_sampler(cfg: Config) -> tuple[BatchSampler, RunInfo]:
    """Load the training tasks' data and build the run learner's batch sampler and the run's :class:`RunInfo`."""
    data = load_training_data(cfg)
    fam = data.family
    sampler = get_learner(cfg).make_sampler(cfg, data)
    low, high = fam.action_bounds()
    info = RunInfo(
        family=fam.name, obs_dim=fam.obs_dim, act_dim=fam.act_dim, max_timestep=fam.max_episode_steps,
        train_tasks=list(data.tasks), rtg_scale=fam.rtg_scale, action_high=[float(x) for x in high],
        norm=data.norm.to_dict(), action_low=[float(x) for x in low],
        task_params={str(t): fam.task_params(t) for t in fam.all_tasks}, tasks_file=fam.tasks_source(),
        data_digests=[episodes_digest(data.episodes, data.prompts)],
    )
    return sampler, info


def _data_history(run_dir: Path, info: RunInfo, data_dir: str) -> list[str]:
    """``data_digests`` of a resumed run: its run.json's list, with this start's digest added when it differs
    from the last (a warning says so: the steps to come learn from other data than the steps before), after
    :data:`~lpdt.runs.UNKNOWN_DATA` when run.json had no list (older, missing or damaged)."""
    try:
        before = list(runs.read_run_info(run_dir).data_digests)
    except DataError:  # no or damaged run.json (rewritten below): what the steps so far learnt from is unknown
        before = []
    now = info.data_digests[-1]
    if not before:
        return [runs.UNKNOWN_DATA, now]
    if before[-1] == now:
        return before
    print(f"warning: resuming {run_dir} on data that differ from those it trained on so far (digest {before[-1][:12]} "
          f"-> {now[:12]}): the datasets in {data_dir} were collected again since (another CPU type "
          "collects float-different data from the same preset). Its run.json records both; `lpdt report` notes it",
          file=sys.stderr, flush=True)
    return [*before, now]


def resume_config(run_dir: str | Path, overrides: list[str] | None = None) -> Config:
    """The saved config of a run, with command-line overrides (e.g. a longer ``train.steps``)."""
    if not (Path(run_dir) / "config.yaml").is_file():
        raise DataError(f"cannot resume {str(run_dir)!r}: it has no config.yaml (was it ever started?)")
    saved = saved_run_config(runs.read_saved_config(run_dir))
    cfg = make_config(base=saved, overrides=overrides)
    if overrides:
        before, after = _flat(to_dict(make_config(base=saved))), _flat(to_dict(cfg))
        changed = [k for k in after if after[k] != before.get(k) and not resume_may_change(k)]
        if changed:
            what = "; ".join(f"{k}: {before.get(k)!r} -> {after[k]!r}" for k in changed[:4])
            raise ConfigError(
                f"`lpdt train --resume` continues {str(run_dir)!r} under the config it was trained with, and "
                f"{', '.join(changed[:4])} would change it ({what}): train a new run for that config instead (without "
                f"--resume; name=... keeps it apart). A resume may change only {', '.join(resume_keys())}, eval.* and "
                "collect.*"
            )
    return config_from_dict({**to_dict(cfg), "name": Path(run_dir).name, "runs_dir": str(Path(run_dir).parent)})


def _flat(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def _check_resumable(run_dir: Path, cfg: Config) -> None:
    """Refuse a resume that would lose or misstate what the run folder holds (before anything is rewritten).

    - ``checkpoints/last.json`` damaged: a DataError naming it (:func:`lpdt.runs.checkpoint.find_checkpoint`);
    - the last checkpoint past ``train.steps``: nothing to train, and the saved config would then claim
      fewer steps than its checkpoint has;
    - no checkpoint, though the run's log or evaluations show one was written (``checkpoints/`` deleted or
      lost): resuming would start at step 0 and overwrite ``metrics.jsonl``. A run killed before its first
      checkpoint (its log ends before ``train.ckpt_every``) restarts as before.
    """
    ck = run_dir / "checkpoints"
    if (ck / "last.json").is_file():
        step = checkpoint_step(run_dir)
        if step > cfg.train.steps:
            earlier = [s for s in saved_steps(run_dir) if s <= cfg.train.steps]
            hint = f"; or evaluate step {earlier[-1]} with `lpdt eval {run_dir} eval.checkpoint={earlier[-1]}`" \
                if earlier else ""
            raise ConfigError(f"run {str(run_dir)!r} is already trained to step {step}, past train.steps="
                              f"{cfg.train.steps}: nothing to train (a resume never goes back); continue it with "
                              f"train.steps above {step}{hint}")
        if step == cfg.train.steps:
            print(f"run {run_dir} is already trained to train.steps={step}: nothing to train "
                  f"(continue it with train.steps=N above {step})")
        return
    steps = saved_steps(run_dir)
    if steps:
        pointer = json.dumps({"step": steps[-1], "path": f"step_{steps[-1]:08d}"})
        raise DataError(f"cannot resume {str(run_dir)!r}: {ck / 'last.json'} is missing though checkpoints of step(s) "
                        f"{', '.join(map(str, steps))} are saved; write {pointer} into it to resume from step "
                        f"{steps[-1]}")
    saved = runs.read_run_config(run_dir).train
    logged = max((r["step"] for r in read_metrics(run_dir / "metrics.jsonl")), default=0)
    evals = sorted(p.name for p in (run_dir / "eval").glob("*.json")) if (run_dir / "eval").is_dir() else []
    if logged >= min(saved.ckpt_every, saved.steps) or evals:
        shown = f"its metrics.jsonl logs training to step {logged}" if logged else "it"
        shown += f" and eval/ holds {', '.join(evals[:3])}" if evals else ""
        raise DataError(
            f"cannot resume {str(run_dir)!r}: its checkpoints are gone ({ck} holds none), but {shown}; resuming would "
            f"start again at step 0 and overwrite that log. Restore {ck} (e.g. from a backup), or delete the run "
            "folder to train it again from the start"
        )


def train(cfg: Config, resume: bool = False, progress: bool | str = True) -> Path:
    """Train (or, with ``resume``, continue) a run; returns its folder ``runs_dir/<name>``.

    ``progress``: True, a bar; ``"lines"``, one line per tenth of the steps with the rate and the time left (a
    sweep's cells, whose bars would interleave); False, nothing.

    To resume, pass the run's own config (:func:`resume_config`).
    """
    return fit(cfg, resume, progress)[0]


RUN_LOCK = ".train.lock"
"""The file in a run folder that :func:`run_lock` locks while a process trains it."""


@contextlib.contextmanager
def run_lock(run_dir: Path) -> Iterator[None]:
    """Hold ``run_dir``'s training lock (:func:`lpdt.utils.exclusive_lock` on its ``.train.lock``) for the block.

    A second process that trains (or a sweep that runs) the same folder at once would interleave checkpoints and
    metrics; it gets :class:`~lpdt.errors.RunBusy` naming the holder instead. Re-entrant in one process (a
    sweep's cell holds it through training and evaluation). A folder the lock itself created is removed again
    when the block leaves nothing else in it (a run that failed before its first file)."""
    created = not run_dir.exists()
    try:
        with exclusive_lock(run_dir / RUN_LOCK, wait=False):
            try:
                yield
            finally:
                if created and [p.name for p in run_dir.iterdir()] == [RUN_LOCK]:
                    (run_dir / RUN_LOCK).unlink()
                    run_dir.rmdir()
    except LockHeld as e:
        raise RunBusy(f"run {str(run_dir)!r} is being trained by {e.holder}; wait for it to finish (or stop it: "
                      f"its checkpoints resume with `lpdt train --resume {run_dir}`)") from None


def fit(cfg: Config, resume: bool = False, progress: bool | str = True) -> tuple[Path, nn.Module]:
    """:func:`train`, also returning the trained model as it is in memory (in training mode). Holds the run's
    :func:`run_lock` while it trains."""
    run_dir = Path(cfg.runs_dir) / run_name(cfg)
    with run_lock(run_dir):
        return _fit(cfg, run_dir, resume, progress)


def _fit(cfg: Config, run_dir: Path, resume: bool, progress: bool | str) -> tuple[Path, nn.Module]:
    learner = get_learner(cfg)
    if resume:
        if not (run_dir / "config.yaml").is_file():
            raise DataError(f"cannot resume {str(run_dir)!r}: it has no config.yaml (was it ever started?)")
        _check_resumable(run_dir, cfg)
    elif any((run_dir / sub / "checkpoints" / "last.json").is_file() for sub in (".", *_stage_dirs(run_dir))):
        raise ConfigError(
            f"run {str(run_dir)!r} already has checkpoints; continue it with `lpdt train --resume {run_dir}` "
            "or choose another name=..."
        )
    cfg = learner.resolve(cfg)
    seed_everything(cfg.train.seed)
    device = resolve_device(cfg.device)
    sampler, info = make_sampler(cfg)
    model = learner.build_model(cfg, info).to(device)
    print(learner.describe(model))
    optimizer = learner.make_optimizer(model, cfg)
    scheduler = learner.make_scheduler(optimizer, cfg)
    if scheduler is not None and cfg.train.warmup_steps > cfg.train.steps:
        print(f"warning: train.warmup_steps={cfg.train.warmup_steps} is longer than train.steps={cfg.train.steps}: "
              f"the learning rate never reaches train.lr (it ends at {cfg.train.steps / cfg.train.warmup_steps:.0%} "
              "of it); lower train.warmup_steps", file=sys.stderr, flush=True)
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
    if resume:  # the run's own file, never mended: only what the resume's overrides changed (train.steps ...)
        _update_saved_config(run_dir, cfg)
    else:
        atomic_write_text(run_dir / "config.yaml", runs.config_file_text(to_dict(cfg)))
    if resume and (start > 0 or _stage_dirs(run_dir)):  # steps (or a stage) already trained, maybe on other data
        info.data_digests = _data_history(run_dir, info, cfg.data_dir)
    info.amp = run_precision(run_dir, cfg, device, resume)
    atomic_write_json(run_dir / "run.json", info.to_json())
    write_params(run_dir, learner.param_counts(model), device)
    learner.prepare(cfg, model, sampler, run_dir, device, progress is True)  # stages before the main one
    # the steps run in the recorded precision (train.amp=fast is decided once, when the run starts)
    step_cfg = cfg if cfg.train.amp == info.amp else replace(cfg, **{"train.amp": info.amp})
    train_steps(step_cfg, model, sampler, optimizer, scheduler, run_dir, start, device, progress, info)
    return run_dir, model


def run_precision(run_dir: Path, cfg: Config, device: torch.device, resume: bool) -> str:
    """The precision of a run's training steps (``bf16`` | ``none``): ``train.amp`` resolved on this machine
    (:func:`lpdt.utils.resolve_amp`) when the run starts; on resume, the one its run.json recorded, so a run
    started where bf16 is fast keeps bf16 on a machine where it is not (with a warning: it will be slow there),
    and the other way round keeps float32."""
    here = resolve_amp(cfg.train.amp, device.type)
    if not resume:
        return here
    try:
        before = runs.read_run_info(run_dir).amp
    except DataError:  # no or damaged run.json: runs before the field trained as train.amp said (auto/bf16/none)
        before = ""
    if not before or before == here:
        return before or here
    if before == "bf16" and device.type == "cpu":
        print(f"warning: {run_dir} trained in bf16 so far (train.amp={cfg.train.amp} where bf16 was fast) and keeps "
              "it, but this CPU has no avx512_bf16: its steps will be many times slower here", file=sys.stderr,
              flush=True)
    return before


def _update_saved_config(run_dir: Path, cfg: Config) -> None:
    """On resume: write into the run's saved ``config.yaml`` only the keys the resume changed (those a resume may
    change, :func:`resume_keys`, ``eval.*``, ``collect.*``), and nothing else: no key it lacks is filled in with
    a default, and an unchanged config is not rewritten."""
    raw = runs.read_saved_config(run_dir)  # complete, or a DataError before anything is written
    before, after = _flat(to_dict(runs.read_run_config(run_dir))), _flat(to_dict(cfg))
    changed = {k: v for k, v in after.items() if v != before.get(k) and resume_may_change(k)}
    if not changed:
        return
    for key, value in changed.items():
        node = raw
        *path, name = key.split(".")
        for part in path:
            node = node.setdefault(part, {})
        node[name] = list(value) if isinstance(value, tuple) else value
    atomic_write_text(run_dir / "config.yaml", runs.config_file_text(raw))


def _stage_dirs(run_dir: Path) -> list[str]:
    """Sub-folders of a run holding a stage's own checkpoints (``worldmodel``, ``encoder``, ...)."""
    if not run_dir.is_dir():
        return []
    return [p.name for p in run_dir.iterdir() if p.is_dir() and (p / "checkpoints").is_dir()]


def _truncate_metrics(path: Path, step: int) -> None:
    """Keep only the well-formed metric lines of steps ``<= step`` (none when ``step`` is 0)."""
    if path.is_file():
        keep = [rec for rec in read_metrics(path) if rec["step"] <= step]
        atomic_write_text(path, "".join(json.dumps(rec) + "\n" for rec in keep))


def train_steps(
    cfg: Config, model: nn.Module, sampler: BatchSampler, optimizer: torch.optim.Optimizer,
    scheduler: Any, run_dir: Path, start: int, device: torch.device, progress: bool | str = True,
    info: RunInfo | None = None,
) -> None:
    """Steps ``start+1 .. cfg.train.steps`` with logging, checkpoints and (``eval_every``) eval curves."""
    t = cfg.train
    writer = _tensorboard(run_dir) if t.tensorboard else None
    wb = _wandb(cfg, run_dir) if t.wandb else None
    curve = _CurveEval(cfg, info, device) if t.eval_every and info is not None else None
    update = get_learner(cfg).make_update(cfg, model, optimizer, device)
    model.train()
    bar = tqdm(total=t.steps, initial=start, desc="train", unit="step", disable=progress is not True,
               dynamic_ncols=True)
    tic, window = time.perf_counter(), []
    began = time.perf_counter()

    def progress_line(step: int) -> None:
        """``progress="lines"``: one line at each tenth of the steps (rate since this start, time left)."""
        if progress != "lines" or step * 10 // t.steps == (step - 1) * 10 // t.steps:
            return
        rate = (step - start) / max(time.perf_counter() - began, 1e-9)
        print(f"{run_dir.name}: step {step:,}/{t.steps:,} ({rate:.2f} steps/s, "
              f"{_duration((t.steps - step) / rate)} left)", flush=True)

    def log_record(rec: dict[str, Any]) -> None:
        log.write(json.dumps(rec) + "\n")
        log.flush()
        scalars = {k: v for k, v in rec.items() if k != "step" and isinstance(v, (int, float))}
        if writer is not None:
            for k, v in scalars.items():
                writer.add_scalar(k, v, rec["step"])
        if wb is not None:
            wb.log(scalars, step=rec["step"])

    with open(run_dir / "metrics.jsonl", "a") as log:
        for step in range(start + 1, t.steps + 1):
            batch = sampler.sample_torch(device)
            parts, gnorm = update(batch)
            if scheduler is not None:
                scheduler.step()
            window.append(parts["loss"])
            bar.update(1)
            progress_line(step)
            if step % t.log_every == 0 or step == t.steps:  # the only host <-> device syncs of a step
                rate = len(window) / max(time.perf_counter() - tic, 1e-9)
                log_record({"step": step, **{k: float(v) for k, v in parts.items()},
                            **({"grad_norm": float(gnorm)} if gnorm is not None else {}), "steps_per_s": rate,
                            "threads": torch.get_num_threads(),
                            **{f"lr_{g.get('name', i)}": g["lr"] for i, g in enumerate(optimizer.param_groups)}})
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


def _duration(seconds: float) -> str:
    return f"{seconds / 3600:.1f} h" if seconds >= 3600 else f"{seconds / 60:.0f} min" if seconds >= 60 else \
        f"{seconds:.0f} s"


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

    def __call__(self, model: nn.Module, step: int) -> dict[str, Any]:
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
