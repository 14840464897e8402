"""One resumable runner for every stage a learner trains before its main one.

Meta-DT's world model, CORRO's CVAE and its contrastive encoder are each a *stage*: a module trained inside
the run, before the policy, by its own optimiser and its own random stream, then frozen. :func:`run_stage`
trains one, resumes it where a kill left it, or only reloads it when it is finished:

- checkpoints (the module, its optimiser, the stage's RNG) go to ``runs/<name>/<stage>/checkpoints/`` like a
  run's own (safetensors + JSON, atomic), every ``ckpt_every`` steps and at the end;
- its losses go to the run's ``metrics.jsonl`` as records ``{"step": 0, "stage": NAME, "stage_step": k, ...,
  "stage_steps_per_s": rate}`` (step 0, so the main stage's records and their resume truncation are
  untouched), then one ``{"stage_train_s": seconds}`` record, which the compute table adds to the run's time
  (:func:`lpdt.runs.stage_seconds`);
- its stream is ``numpy.random.default_rng([train seed, rng_key])``, its own: the main stage's batches and
  torch RNG states do not move when a stage is added, resumed or skipped;
- once the main stage has begun, a changed budget is refused (the policy learnt from this stage's result).

Meta-DT's runs before this runner existed logged ``wm_step`` / ``wm_steps_per_s`` / ``wm_train_s`` and saved
their stream as ``wm_rng``; both are still read (:data:`LEGACY_KEYS`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn
from tqdm.auto import tqdm

from lpdt.errors import ConfigError
from lpdt.runs import read_metrics
from lpdt.runs.checkpoint import (
    find_checkpoint,
    load_model_state,
    load_training_state,
    restore_torch_rngs,
    save_checkpoint,
    torch_rng_states,
)
from lpdt.utils import atomic_write_text

LEGACY_KEYS = {"stage_step": "wm_step", "stage_steps_per_s": "wm_steps_per_s", "stage_train_s": "wm_train_s",
               "stage_rng": "wm_rng"}
"""Each key of a stage's records and checkpoints -> its name in Meta-DT's world-model records before this runner."""


def _get(rec: dict[str, Any], key: str, default: Any = None) -> Any:
    return rec.get(key, rec.get(LEGACY_KEYS[key], default))


def stage_train_seconds(records: list[dict[str, Any]], stage: str) -> float:
    """Training seconds of a stage from its logged throughput (sum of steps / rate)."""
    t, prev = 0.0, 0
    for r in sorted((r for r in records if r.get("stage") == stage and _get(r, "stage_steps_per_s")),
                    key=lambda r: _get(r, "stage_step")):
        t += (int(_get(r, "stage_step")) - prev) / float(_get(r, "stage_steps_per_s"))
        prev = int(_get(r, "stage_step"))
    return t


def run_stage(name: str, run_dir: Path, module: nn.Module, optimizer: torch.optim.Optimizer, steps: int,
              step_fn: Callable[[np.random.Generator], dict[str, float]], seed: int, ckpt_every: int,
              log_every: int, device: torch.device, progress: bool = True, rng_key: int | None = None,
              steps_key: str = "", desc: str = "", show: str = "") -> None:
    """Train ``module`` for ``steps`` steps of ``step_fn(rng) -> losses`` (it does its own forward, backward and
    optimiser step), or resume it, or just reload it when it is finished; then freeze it (``requires_grad=False``,
    eval mode). See the module docstring.

    ``rng_key`` (default: the sum of ``name``'s character codes) keys the stage's stream; ``steps_key`` names the
    config key of ``steps`` in the errors (e.g. ``model.metadt.wm_steps``); ``desc`` labels the progress bar
    (default ``name``) and ``show`` the loss it shows.
    """
    sdir = Path(run_dir) / name
    module.requires_grad_(True)
    key = sum(map(ord, name)) if rng_key is None else int(rng_key)
    rng = np.random.default_rng([int(seed), key])  # the stage's own stream, the same in every process
    start = 0
    if (sdir / "checkpoints" / "last.json").is_file():
        ckpt = find_checkpoint(sdir)
        load_model_state(module, ckpt)
        rngs = torch_rng_states()
        meta = load_training_state(ckpt, optimizer, None, device)
        restore_torch_rngs(rngs)  # the main stage's torch RNGs (CPU and CUDA) are its own (restored by its resume)
        rng.bit_generator.state = _get(meta, "stage_rng")
        start = int(meta["step"])
    metrics = Path(run_dir) / "metrics.jsonl"
    fix = f"resume with {steps_key}={start}" if steps_key else "resume with the run's own config"
    if start != steps and (Path(run_dir) / "checkpoints" / "last.json").is_file():
        asked = f"{steps_key}={steps}" if steps_key else f"{steps} are asked"
        raise ConfigError(f"run {str(run_dir)!r}: its main stage was trained after {start} steps of stage {name!r}, "
                          f"but {asked}; {fix}, or start a new run")
    if start > steps:
        asked = f"{steps_key}={steps}" if steps_key else f"the {steps} asked"
        raise ConfigError(f"run {str(run_dir)!r}: stage {name!r} already has {start} steps, more than {asked}; {fix}")
    if start < steps:
        keep = [r for r in read_metrics(metrics) if r.get("stage") != name
                or (int(_get(r, "stage_step", 0)) <= start and _get(r, "stage_train_s") is None)]
        if metrics.is_file():
            atomic_write_text(metrics, "".join(json.dumps(r) + "\n" for r in keep))
        module.train()
        bar = tqdm(total=steps, initial=start, desc=desc or name, unit="step", disable=not progress,
                   dynamic_ncols=True)
        tic, n = time.perf_counter(), 0
        with open(metrics, "a") as log:
            for step in range(start + 1, steps + 1):
                parts = step_fn(rng)
                n += 1
                bar.update(1)
                if step % log_every == 0 or step == steps:
                    rate = n / max(time.perf_counter() - tic, 1e-9)
                    log.write(json.dumps({"step": 0, "stage": name, "stage_step": step, **parts,
                                          "stage_steps_per_s": rate}) + "\n")
                    log.flush()
                    if show:
                        bar.set_postfix(loss=f"{parts[show]:.4f}", refresh=False)
                    tic, n = time.perf_counter(), 0
                if step % ckpt_every == 0 or step == steps:
                    save_checkpoint(sdir, step, module, optimizer, extra={"stage_rng": rng.bit_generator.state})
        bar.close()
        total = stage_train_seconds(read_metrics(metrics), name)
        with open(metrics, "a") as log:
            log.write(json.dumps({"step": 0, "stage": name, "stage_step": steps, "stage_train_s": total}) + "\n")
    module.requires_grad_(False)
    module.eval()
