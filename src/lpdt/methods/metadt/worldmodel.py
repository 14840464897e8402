"""Meta-DT's first stage: pre-train the world model (context encoder + decoder), then freeze it.

``lpdt train`` with ``model.variant=metadt`` runs it inside the same run, before the policy
(:func:`prepare_metadt`, the Meta-DT learner's ``prepare``, run by :func:`lpdt.train.loop.fit`): one
command, one run folder, one config, and a resume continues whichever stage was interrupted. The stage:

- draws ``model.metadt.wm_batch_size`` transitions (s, a, r, s') uniformly over every training task's
  data, each with the h transitions before it; loss = reward MSE + ``state_weight`` · next-state MSE;
  Adam at ``wm_lr``, gradient-norm clip ``wm_grad_clip`` (Meta-DT's ``train_context.py``);
- runs on the stage runner every learner's stages share (:func:`lpdt.learners.stage.run_stage`): logs
  ``wm_loss``, ``wm_reward_mse``, ``wm_state_mse`` to the run's ``metrics.jsonl`` as records ``{"step": 0,
  "stage": "worldmodel", "stage_step": k, ...}``, then one ``stage_train_s`` record; checkpoints under
  ``runs/<name>/worldmodel/checkpoints/`` every ``train.ckpt_every`` steps and at the end, and resumes from
  there; its stream is ``[train.seed, 1]``, as before the shared runner (runs before it logged ``wm_step`` /
  ``wm_train_s``, still read);
- no test-task data: Meta-DT's code keeps the world model with the lowest loss on a batch of the
  *test* tasks' data; lpdt keeps the last one.

Then the world model is frozen (it is also stored in every policy checkpoint) and the sampler
scores the prompt set's windows with it (the complementary prompt).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from lpdt.config import Config
from lpdt.data.arrays import to_torch
from lpdt.learners.stage import run_stage
from lpdt.methods.metadt.model import MetaDT, world_model_loss
from lpdt.methods.metadt.sampler import MetaDTSampler
from lpdt.utils import atomic_write_json

STAGE = "worldmodel"


def train_world_model(cfg: Config, model: MetaDT, sampler: MetaDTSampler, run_dir: Path,
                      device: torch.device, progress: bool = True) -> None:
    """Train (or resume, or just reload when finished) ``model.world``; leaves it frozen."""
    m = cfg.model.metadt
    world = model.world
    world.requires_grad_(True)
    opt = torch.optim.Adam(world.parameters(), lr=m.wm_lr)

    def step(rng: np.random.Generator) -> dict[str, float]:
        batch = to_torch(sampler.world_batch(rng, m.wm_batch_size), device)
        loss, parts = world_model_loss(world(batch), batch, m.state_weight)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(world.parameters(), m.wm_grad_clip)
        opt.step()
        return parts

    run_stage(STAGE, run_dir, world, opt, m.wm_steps, step, cfg.train.seed, cfg.train.ckpt_every, m.wm_log_every,
              device, progress, rng_key=1, steps_key="model.metadt.wm_steps", desc="world model", show="wm_loss")


def prepare_metadt(cfg: Config, model: MetaDT, sampler: MetaDTSampler, run_dir: Path, device: torch.device,
                   progress: bool = True) -> None:
    """Stage 1 (world model) and what the policy stage needs from it: the prompt windows' scores."""
    train_world_model(cfg, model, sampler, run_dir, device, progress)
    sampler.set_world(model.world, device)
    params = Path(run_dir) / "params.json"
    rec = json.loads(params.read_text()) if params.is_file() else {}
    rec["world_model"] = sum(p.numel() for p in model.world.parameters())
    atomic_write_json(params, rec)
