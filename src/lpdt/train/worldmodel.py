"""Meta-DT's first stage: pre-train the world model (context encoder + decoder), then freeze it.

``lpdt train`` with ``model.variant=metadt`` runs it inside the same run, before the policy
(:func:`prepare_metadt`, the Meta-DT learner's ``prepare`` stage, run by :func:`lpdt.train.loop.fit`): one
command, one run folder, one config, and a resume continues whichever stage was interrupted. The stage:

- draws ``model.metadt.wm_batch_size`` transitions (s, a, r, s') uniformly over every training task's
  data, each with the h transitions before it; loss = reward MSE + ``state_weight`` · next-state MSE;
  Adam at ``wm_lr``, gradient-norm clip ``wm_grad_clip`` (Meta-DT's ``train_context.py``);
- logs ``wm_loss``, ``wm_reward_mse``, ``wm_state_mse``, ``wm_steps_per_s`` to the run's
  ``metrics.jsonl`` (records ``{"step": 0, "stage": "worldmodel", "wm_step": k, ...}``: step 0, so the
  policy's records and their resume truncation are untouched), then one ``wm_train_s`` record (the
  stage's training seconds, which the compute table adds to the policy's time);
- checkpoints under ``runs/<name>/worldmodel/checkpoints/`` like any run (safetensors + JSON,
  atomic; every ``train.ckpt_every`` steps and at the end), and resumes from there;
- no test-task data: Meta-DT's code keeps the world model with the lowest loss on a batch of the
  *test* tasks' data; lpdt keeps the last one.

Then the world model is frozen (it is also stored in every policy checkpoint) and the sampler
scores the prompt set's windows with it (the complementary prompt).
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from lpdt.config import Config
from lpdt.data.metadt_sampler import MetaDTSampler, to_torch
from lpdt.errors import ConfigError
from lpdt.models.metadt import MetaDT, world_model_loss
from lpdt.runs import read_metrics
from lpdt.train.checkpoint import (
    find_checkpoint,
    load_model_state,
    load_training_state,
    restore_torch_rngs,
    save_checkpoint,
    torch_rng_states,
)
from lpdt.utils import atomic_write_json, atomic_write_text

STAGE = "worldmodel"


def _read(path: Path) -> list[dict[str, Any]]:
    return read_metrics(path)


def _keep_until(path: Path, wm_step: int) -> None:
    """Drop world-model records past ``wm_step`` (logged after the checkpoint a resume starts from)."""
    if not path.is_file():
        return
    keep = [r for r in _read(path) if r.get("stage") != STAGE or (int(r.get("wm_step", 0)) <= wm_step
                                                                    and "wm_train_s" not in r)]
    atomic_write_text(path, "".join(json.dumps(r) + "\n" for r in keep))


def world_train_seconds(records: list[dict[str, Any]]) -> float:
    """Training seconds of the world-model stage from its logged throughput (sum of steps / rate)."""
    t, prev = 0.0, 0
    for r in sorted((r for r in records if r.get("stage") == STAGE and r.get("wm_steps_per_s")),
                    key=lambda r: r["wm_step"]):
        t += (int(r["wm_step"]) - prev) / float(r["wm_steps_per_s"])
        prev = int(r["wm_step"])
    return t


def train_world_model(cfg: Config, model: MetaDT, sampler: MetaDTSampler, run_dir: Path,
                      device: torch.device, progress: bool = True) -> None:
    """Train (or resume, or just reload when finished) ``model.world``; leaves it frozen."""
    m = cfg.model.metadt
    world = model.world
    wm_dir = Path(run_dir) / STAGE
    world.requires_grad_(True)
    opt = torch.optim.Adam(world.parameters(), lr=m.wm_lr)
    rng = np.random.default_rng([cfg.train.seed, 1])  # its own stream: the policy's batches do not move
    start = 0
    if (wm_dir / "checkpoints" / "last.json").is_file():
        ckpt = find_checkpoint(wm_dir)
        load_model_state(world, ckpt)
        rngs = torch_rng_states()
        meta = load_training_state(ckpt, opt, None, device)
        restore_torch_rngs(rngs)  # the policy stage's torch RNGs (CPU and CUDA) are its own (restored by its resume)
        rng.bit_generator.state = meta["wm_rng"]
        start = int(meta["step"])
    metrics = Path(run_dir) / "metrics.jsonl"
    if start != m.wm_steps and (Path(run_dir) / "checkpoints" / "last.json").is_file():
        raise ConfigError(
            f"run {str(run_dir)!r}: its policy was trained on a world model of {start} steps, but "
            f"model.metadt.wm_steps={m.wm_steps}; resume with model.metadt.wm_steps={start}, or start a new run"
        )
    if start > m.wm_steps:
        raise ConfigError(f"run {str(run_dir)!r}: its world model already has {start} steps, more than "
                          f"model.metadt.wm_steps={m.wm_steps}; resume with model.metadt.wm_steps={start}")
    if start < m.wm_steps:
        _keep_until(metrics, start)
        world.train()
        bar = tqdm(total=m.wm_steps, initial=start, desc="world model", unit="step", disable=not progress,
                   dynamic_ncols=True)
        tic, n = time.perf_counter(), 0
        with open(metrics, "a") as log:
            for step in range(start + 1, m.wm_steps + 1):
                batch = to_torch(sampler.world_batch(rng, m.wm_batch_size), device)
                loss, parts = world_model_loss(world(batch), batch, m.state_weight)
                opt.zero_grad(set_to_none=True)
                loss.backward()
                torch.nn.utils.clip_grad_norm_(world.parameters(), m.wm_grad_clip)
                opt.step()
                n += 1
                bar.update(1)
                if step % m.wm_log_every == 0 or step == m.wm_steps:
                    rate = n / max(time.perf_counter() - tic, 1e-9)
                    log.write(json.dumps({"step": 0, "stage": STAGE, "wm_step": step, **parts,
                                          "wm_steps_per_s": rate}) + "\n")
                    log.flush()
                    bar.set_postfix(loss=f"{parts['wm_loss']:.4f}", refresh=False)
                    tic, n = time.perf_counter(), 0
                if step % cfg.train.ckpt_every == 0 or step == m.wm_steps:
                    save_checkpoint(wm_dir, step, world, opt, extra={"wm_rng": rng.bit_generator.state})
        bar.close()
        total = world_train_seconds(_read(metrics))
        with open(metrics, "a") as log:
            log.write(json.dumps({"step": 0, "stage": STAGE, "wm_step": m.wm_steps, "wm_train_s": total}) + "\n")
    world.requires_grad_(False)
    world.eval()


def prepare_metadt(cfg: Config, model: MetaDT, sampler: MetaDTSampler, run_dir: Path, device: torch.device,
                   progress: bool = True) -> None:
    """Stage 1 (world model) and what the policy stage needs from it: the prompt windows' scores."""
    train_world_model(cfg, model, sampler, run_dir, device, progress)
    sampler.set_world(model.world, device)
    params = Path(run_dir) / "params.json"
    rec = json.loads(params.read_text()) if params.is_file() else {}
    rec["world_model"] = sum(p.numel() for p in model.world.parameters())
    atomic_write_json(params, rec)
