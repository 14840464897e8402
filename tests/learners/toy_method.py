"""A method family defined in tests/ alone: ``model.variant=toy`` with its own options section ``model.toy``.

A linear behaviour-cloning policy on (state, task context): the context is the mean (state, action) of the test
task's prompt episode. It has a resumable stage before its main one (fitting the context scale), so the toy
exercises every hook the harness calls: options section, cross-field rule, named method, sampler, model, stage,
optimiser, update, prompts, policy, eval-file label and extras.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
import torch
from torch import nn

from lpdt import registry
from lpdt.config import Options
from lpdt.data.arrays import to_torch
from lpdt.errors import ConfigError
from lpdt.learners.base import Learner, TestPrompts
from lpdt.learners.stage import run_stage

VARIANT = "toy"


@dataclass(frozen=True)
class ToyConfig(Options, section="toy"):
    """The toy's options."""

    hidden: int = 8
    """Width of the toy's hidden layer."""
    stage_steps: int = 3
    """Steps of the toy's stage before its main one."""
    mode: str = "mean"
    """How the context is pooled: ``mean`` or ``last``."""

    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {"mode": ("mean", "last")}
    RANGES: ClassVar[dict[str, str]] = {"hidden": ">=1", "stage_steps": ">=1"}


def check(model: Any) -> None:
    if model.reg != "none":
        raise ConfigError("model.variant=toy has no prompt to regularise; set model.reg=none")


class ToySampler:
    def __init__(self, episodes: dict, tasks: list[int], norm: Any, seed: int) -> None:
        self.rows = []
        for t in tasks:
            for ep in episodes[t]:
                ctx = np.concatenate([ep.observations.mean(0), ep.actions.mean(0)])
                for s, a in zip(ep.observations, ep.actions, strict=True):
                    self.rows.append((norm.apply(s), ctx, a))
        self.rng = np.random.default_rng([seed, 99])

    def sample(self) -> dict[str, np.ndarray]:
        idx = self.rng.integers(len(self.rows), size=16)
        return {k: np.stack([self.rows[i][j] for i in idx]).astype(np.float32)
                for j, k in enumerate(("obs", "ctx", "act"))}

    def sample_torch(self, device: Any = "cpu") -> dict[str, torch.Tensor]:
        return to_torch(self.sample(), device)

    def rng_state(self) -> dict:
        return self.rng.bit_generator.state

    def set_rng_state(self, state: dict) -> None:
        self.rng.bit_generator.state = state


class ToyModel(nn.Module):
    def __init__(self, obs_dim: int, act_dim: int, hidden: int) -> None:
        super().__init__()
        self.scale = nn.Linear(obs_dim + act_dim, obs_dim + act_dim)  # trained by the stage
        self.net = nn.Sequential(nn.Linear(2 * obs_dim + act_dim, hidden), nn.Tanh(), nn.Linear(hidden, act_dim))

    def forward(self, obs: torch.Tensor, ctx: torch.Tensor) -> torch.Tensor:
        return self.net(torch.cat([obs, self.scale(ctx)], -1))


class ToyPolicy:
    def __init__(self, model: ToyModel, contexts: list[dict[str, np.ndarray]], norm: Any) -> None:
        self.model, self.norm = model, norm
        self.ctx = torch.as_tensor(np.stack([c["ctx"] for c in contexts]), dtype=torch.float32)

    def reset(self, n: int) -> None:
        assert n == len(self.ctx)

    @torch.inference_mode()
    def act(self, obs: np.ndarray, t: int) -> np.ndarray:
        return self.model(torch.as_tensor(self.norm.apply(obs), dtype=torch.float32), self.ctx).numpy()

    def observe(self, rewards: np.ndarray) -> None:
        pass


class ToyLearner(Learner):
    variant: ClassVar[str] = VARIANT
    prompted: ClassVar[bool] = False

    def make_sampler(self, cfg: Any, data: Any) -> ToySampler:
        return ToySampler(data.episodes, data.tasks, data.norm, cfg.train.seed)

    def build_model(self, cfg: Any, info: Any) -> ToyModel:
        torch.manual_seed(cfg.train.seed)
        return ToyModel(info.obs_dim, info.act_dim, cfg.model.toy.hidden)

    def prepare(self, cfg: Any, model: nn.Module, sampler: Any, run_dir: Any, device: Any,
                progress: bool = True) -> None:
        opt = torch.optim.Adam(model.scale.parameters(), lr=1e-2)

        def step(rng: np.random.Generator) -> dict[str, float]:
            ctx = torch.as_tensor(sampler.sample()["ctx"])
            loss = (model.scale(ctx) - ctx).pow(2).mean()  # learn the identity
            opt.zero_grad()
            loss.backward()
            opt.step()
            return {"toy_stage_loss": float(loss.detach())}

        run_stage("toystage", run_dir, model.scale, opt, cfg.model.toy.stage_steps, step, cfg.train.seed,
                  cfg.train.ckpt_every, 1, device, progress)

    def make_optimizer(self, model: nn.Module, cfg: Any) -> torch.optim.Optimizer:
        return torch.optim.Adam([p for p in model.parameters() if p.requires_grad], lr=cfg.train.lr)

    def make_update(self, cfg: Any, model: nn.Module, optimizer: torch.optim.Optimizer, device: Any) -> Any:
        def update(batch: dict[str, torch.Tensor]) -> tuple[dict[str, torch.Tensor], None]:
            loss = (model(batch["obs"], batch["ctx"]) - batch["act"]).pow(2).mean()
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
            return {"loss": loss.detach()}, None

        return update

    def test_prompts(self, model: nn.Module, cfg: Any, ecfg: Any, fam: Any, prompts: Any, tasks: list[int],
                     rng: np.random.Generator, seed: int, norm: Any, info: Any, target: Any, device: Any,
                     policy: Any) -> TestPrompts:
        windows = {}
        for t in tasks:
            ep = prompts[t][int(rng.integers(len(prompts[t])))]
            windows[t] = {"ctx": np.concatenate([ep.observations.mean(0), ep.actions.mean(0)]).astype(np.float32)}
        return TestPrompts(windows)

    def make_policy(self, model: nn.Module, mcfg: Any, ecfg: Any, env_prompts: list[dict[str, np.ndarray]],
                    norm: Any, rtg_scale: float, target: Any, max_steps: int, act_dim: int, device: Any) -> ToyPolicy:
        return ToyPolicy(model, env_prompts, norm)

    def result_extras(self, cfg: Any, ecfg: Any, per_seed: list[dict[str, Any]]) -> dict[str, Any]:
        return {"toy_mode": cfg.model.toy.mode}


def register() -> None:
    registry.register(VARIANT, ToyLearner, section="toy", options=ToyConfig, check=check,
                      resume_keys=("model.toy.stage_steps",), family=__name__)
    registry.register_named("toy-bc", ["model.variant=toy", "model.reg=none"])


def unregister() -> None:
    registry.unregister(VARIANT)
    registry.unregister_named("toy-bc")
