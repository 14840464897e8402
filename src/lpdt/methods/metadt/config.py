"""Meta-DT's options section ``model.metadt`` and its cross-field rule."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

from lpdt.config import Options
from lpdt.errors import ConfigError


@dataclass(frozen=True)
class MetaDTConfig(Options, section="metadt"):
    """Meta-DT (Wang et al., NeurIPS 2024; ``model.variant=metadt``): a world model whose context
    encoder gives a task representation per step, and the complementary prompt (docs/fidelity.md)."""

    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {"prompt": ("complementary", "none"),
                                                     "select": ("max", "proportional")}
    RANGES: ClassVar[dict[str, str]] = {
        **{k: ">=1" for k in ("context_dim", "context_hidden", "horizon", "wm_steps", "wm_batch_size",
                              "wm_log_every")},
        "wm_lr": ">0", "wm_grad_clip": ">0", "state_weight": ">=0", "no_prompt_steps": ">=0"}

    context_dim: int = 16
    """Size of the task representation z (Meta-DT's ``context_dim``)."""
    context_hidden: int = 128
    """Width of the context encoder's GRU and of the decoder MLPs (Meta-DT's ``context_hidden_dim``)."""
    horizon: int = 4
    """h: the encoder reads the h transitions (s, a, r) before step t to give z_t (zeros before the
    episode starts; Meta-DT's ``context_horizon``)."""
    wm_steps: int = 2000
    """Gradient steps of the world-model stage (encoder + reward/next-state decoder), run before the
    policy on the training tasks' transitions; then frozen."""
    wm_batch_size: int = 256
    """Transitions per world-model batch (drawn uniformly over every training task's data)."""
    wm_lr: float = 1e-3
    """Adam learning rate of the world model (Meta-DT's ``context_lr``)."""
    wm_grad_clip: float = 1.0
    """Gradient-norm clip of the world model (Meta-DT's 1.0)."""
    wm_log_every: int = 100
    """Write world-model losses to the run's metrics every this many of its steps."""
    state_weight: float = 1.0
    """Weight of the next-state loss beside the reward loss, and of the next-state error beside the
    reward error when ranking prompt segments. 0 reproduces Meta-DT's code for reward-varying
    families (point_robot, cheetah, ant: reward decoder only)."""
    prompt: str = "complementary"
    """``complementary``: few-shot — a K*-step prompt, the segment of a demonstration where the world
    model errs most, in training (the training task's prompt set) and at test time (the test task's
    prompt set); ``none``: zero-shot — no prompt in training or at test time, the task is known only
    from the representation of the agent's own recent transitions."""
    select: str = "max"
    """How the complementary segment is chosen among the windows of an episode: ``max`` — the window
    with the largest summed prediction error (the paper's rule); ``proportional`` — drawn with
    probability proportional to it (what Meta-DT's released code does)."""
    no_prompt_steps: int = 0
    """prompt=complementary: the first this many policy steps train without a prompt (Meta-DT's
    ``warm_train``: 20k of 100k steps); 0 uses the prompt from the first step."""



def check(model: Any) -> None:
    """No prompt regulariser where Meta-DT trains without a prompt (zero-shot, or the prompt-free warm-up)."""
    m = model.metadt
    if model.reg != "none" and (m.prompt == "none" or m.no_prompt_steps > 0):
        raise ConfigError(
            f"model.reg={model.reg} regularises the prompt, but Meta-DT trains without one "
            f"(model.metadt.prompt={m.prompt}, no_prompt_steps={m.no_prompt_steps}); set model.reg=none, "
            "or model.metadt.prompt=complementary with model.metadt.no_prompt_steps=0"
        )
