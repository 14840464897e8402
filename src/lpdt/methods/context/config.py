"""The options sections of the context-based methods, ``model.corro`` and ``model.csro``, and their rule.

Both have the same offline actor-critic fields (``z_dim``, ``hidden``, ``lr``, ``gamma``, ``tau``, ``meta_batch``,
``batch_size``), with their own references' defaults, so each class declares them with its own docstrings and
the ranges they share are one table (:data:`_COMMON_RANGES`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

from lpdt.config import Options
from lpdt.errors import ConfigError

ACTION_UNITS = ("unit", "env")
"""Values of ``actions`` (:class:`lpdt.methods.context.common.ActionMap`, which checks the same tuple)."""

CODE_SCALES = ("unit", "standardised")
"""Values of ``model.corro.codes``."""

INPUT_SCALES = ("raw", "standardised")
"""Values of ``model.corro.inputs``."""

_COMMON_RANGES: dict[str, str] = {**{k: ">=1" for k in ("z_dim", "hidden", "meta_batch", "batch_size")},
                                  "lr": ">0", "gamma": "[0,1]", "tau": "(0,1]"}
"""Ranges of the actor-critic fields both sections have."""


@dataclass(frozen=True)
class CORROConfig(Options, section="corro"):
    """CORRO (Yuan & Lu, ICML 2022; ``model.variant=corro``): a contrastively pre-trained transition encoder,
    an attention aggregator and SAC on ``cat(state, task vector)``; defaults are PKU-RL/CORRO's (docs/fidelity.md).
    The offline-RL stage runs ``train.steps`` updates (the reference: 1000 iterations x 200 = 200k)."""

    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {"negatives": ("generative", "reward"), "actions": ACTION_UNITS,
                                                      "codes": CODE_SCALES, "inputs": INPUT_SCALES}
    LEGACY: ClassVar[dict[str, Any]] = {"actions": "env", "codes": "unit", "inputs": "raw"}
    RANGES: ClassVar[dict[str, str]] = {
        **_COMMON_RANGES,
        **{k: ">=1" for k in ("encoder_hidden", "cvae_hidden", "cvae_latent", "cvae_steps", "cvae_batch_size",
                              "encoder_steps", "encoder_batch_size", "negatives_n", "stage_log_every")},
        **{k: ">0" for k in ("cvae_lr", "encoder_lr", "temperature")},
        **{k: ">=0" for k in ("cvae_beta", "reward_std", "alpha", "cql_weight")}}

    actions: str = "unit"
    """Units of the actions every network sees: ``unit`` — [-1, 1], mapped from and to the env's box at the
    boundary (both references' ``NormalizedBoxEnv``; on Point-robot, whose box is ±0.1, the data's actions x10);
    ``env`` — the env's own units (the runs made before this option). The same on a [-1, 1] box (MuJoCo)."""
    z_dim: int = 5
    """Size of a transition's code and of the task vector."""
    codes: str = "unit"
    """How the frozen encoder's codes enter the aggregator: ``unit`` — as the encoder gives them (unit vectors, the
    reference's ``normalize_z``); ``standardised`` — each dimension shifted and scaled by the mean and the std over
    the training tasks of the tasks' mean codes, computed once after the encoder stage and kept in the model
    (``code_mean``, ``code_std``): the codes' task information at the scale of a task parameter. A deliberate
    difference (docs/fidelity.md): on Point-robot's replay data the unit codes vary 0.03-0.19 a dimension from
    task to task (the goal: 0.6) and SAC on them ends below the random policy (benchmarks/context_oracle.py)."""
    inputs: str = "raw"
    """What the transition encoder reads: ``raw`` — (s, a, r, s') as stored (the reference); ``standardised`` —
    each of those input dimensions shifted and scaled by its mean and std over every training transition, computed
    once before the stages and kept in the model (the encoder's ``input_mean``, ``input_std``; the CVAE stays on
    raw values). A deliberate difference (docs/fidelity.md): on Cheetah-vel's replay data an encoder on raw inputs
    stays at chance even with the true other-task rewards as its negatives, and leaves it standardised
    (benchmarks/corro_negatives.py). With ``negatives=generative`` a standardised encoder tells the CVAE's
    decoded s' from real ones more than it tells tasks (on Cheetah-vel its loss falls to 0.22 while its codes
    find a transition's task 2.5x as often as chance; the true-reward negatives: 5.4x). With
    ``negatives=reward`` the replay cells on Cheetah-vel return -104.4 over 3 seeds, against -252.8 raw."""
    encoder_hidden: tuple[int, ...] = (64, 64)
    """Hidden widths of the transition encoder over (s, a, r, s')."""
    negatives: str = "generative"
    """How negatives are made: ``generative`` — (s', r) decoded by a conditional VAE at the query's (s, a) with
    z ~ N(0, I) (the reference's default ``relabel_type``); ``reward`` — reward randomisation, r + N(0, reward_std²)."""
    negatives_n: int = 16
    """Negatives per query."""
    reward_std: float = 0.5
    """negatives=reward: std of the reward noise."""
    temperature: float = 0.1
    """τ of the contrastive loss (dot products of unit codes / τ)."""
    cvae_hidden: int = 64
    """Width of the CVAE's hidden layer (the reference: 64 on Cheetah and Point-robot, 128 on Ant)."""
    cvae_latent: int = 5
    """Latent size of the CVAE (the reference: 5 on Cheetah and Point-robot, 64 on Ant)."""
    cvae_beta: float = 0.2
    """β of the CVAE loss β·KL + MSE(s') + MSE(r)."""
    cvae_steps: int = 2000
    """Gradient steps of the CVAE stage (negatives=generative only), on the training tasks' transitions."""
    cvae_batch_size: int = 128
    """Transitions per CVAE batch."""
    cvae_lr: float = 3e-4
    """Adam learning rate of the CVAE."""
    encoder_steps: int = 2000
    """Gradient steps of the contrastive stage (the reference: 200k, its checkpoint at 180k is the one used)."""
    encoder_batch_size: int = 64
    """Queries per contrastive batch."""
    encoder_lr: float = 3e-4
    """Adam learning rate of the encoder."""
    stage_log_every: int = 100
    """Write the CVAE's and the encoder's losses to the run's metrics every this many of their steps."""
    hidden: tuple[int, ...] = (256, 256)
    """Hidden widths of the actor and of each Q network (the reference: 64, 64 on Point-robot)."""
    lr: float = 3e-4
    """Adam learning rate of the actor, the critics and the aggregator."""
    gamma: float = 0.99
    """Discount."""
    tau: float = 0.005
    """Polyak rate of the target critics."""
    alpha: float = 0.2
    """Fixed entropy coefficient of SAC."""
    meta_batch: int = 16
    """Training tasks per update (all of them when there are fewer)."""
    batch_size: int = 256
    """Transitions per task per update."""
    cql_weight: float = 0.0
    """Weight of a CQL(H) term on the critics; 0 (off) as in every reference config."""



@dataclass(frozen=True)
class CSROConfig(Options, section="csro"):
    """CSRO (Gao et al., NeurIPS 2023; ``model.variant=csro``): a transition encoder trained by max-min mutual
    information (a CLUB upper bound) plus FOCAL's distance-metric loss, and BRAC (SAC with a dual-KL behaviour
    penalty) on ``cat(state, task vector)``; defaults are MoreanP/CSRO's Cheetah-vel config (docs/fidelity.md).
    The offline-RL stage runs ``train.steps`` updates (the reference: 105 iterations x 1000 = 105k)."""

    CHOICES: ClassVar[dict[str, tuple[str, ...]]] = {"actions": ACTION_UNITS}
    LEGACY: ClassVar[dict[str, Any]] = {"actions": "env"}
    RANGES: ClassVar[dict[str, str]] = {
        **_COMMON_RANGES,
        **{k: ">=1" for k in ("encoder_hidden", "club_hidden", "dual_steps", "context_batch")},
        **{k: ">0" for k in ("dual_lr", "penalty_max", "reward_scale")},
        **{k: ">=0" for k in ("club_weight", "club_fit_weight", "focal_weight", "penalty_init", "penalty_target",
                              "penalty_lr", "gp_weight")}}

    actions: str = "unit"
    """Units of the actions every network sees: ``unit`` — [-1, 1], mapped from and to the env's box at the
    boundary (both references' ``NormalizedBoxEnv``; on Point-robot, whose box is ±0.1, the data's actions x10);
    ``env`` — the env's own units (the runs made before this option). The same on a [-1, 1] box (MuJoCo)."""
    z_dim: int = 20
    """Size of the task vector (the reference's ``latent_size``)."""
    encoder_hidden: tuple[int, ...] = (200, 200, 200)
    """Hidden widths of the encoder over (s, a, r) (ReLU, tanh output)."""
    club_hidden: tuple[int, ...] = (200, 200, 200)
    """Hidden widths of the CLUB network q(z | s, a)."""
    club_weight: float = 10.0
    """Weight of the CLUB upper bound in the encoder's loss (the reference: 10 on Cheetah-vel, 25 on Point-robot,
    50 on Ant-goal)."""
    club_fit_weight: float = 10.0
    """Weight of the CLUB network's own negative log-likelihood."""
    focal_weight: float = 10.0
    """Weight of FOCAL's distance-metric loss on the task vectors."""
    brac: bool = True
    """BRAC's dual-KL behaviour penalty in the actor's loss (the reference: on for MuJoCo, off — plain SAC —
    on Point-robot)."""
    penalty_init: float = 50.0
    """Initial penalty weight α (the reference: 50 on Cheetah-vel, 500 by default)."""
    penalty_max: float = 2000.0
    """Cap of α."""
    penalty_target: float = 0.05
    """Target divergence of α's dual step α += penalty_lr · (divergence − target)."""
    penalty_lr: float = 1.0
    """Step size of α's dual update."""
    dual_steps: int = 3
    """Updates of the dual-KL critic per update step."""
    dual_lr: float = 1e-4
    """Adam learning rate of the dual-KL critic."""
    gp_weight: float = 5.0
    """Weight of the dual critic's (value) penalty (the reference's 5 · relu(|c| − 1)²)."""
    hidden: tuple[int, ...] = (256, 256, 256)
    """Hidden widths of the actor, each Q, V and the dual critic."""
    lr: float = 3e-4
    """Adam learning rate of the actor, Q, V, the encoder and the CLUB network."""
    reward_scale: float = 5.0
    """Reward scale of the Q target (the reference: 5 on MuJoCo, 100 on Point-robot)."""
    gamma: float = 0.99
    """Discount (the reference: 0.9 on Point-robot)."""
    tau: float = 0.005
    """Polyak rate of the target V."""
    meta_batch: int = 16
    """Training tasks per update, distinct (all of them when there are fewer)."""
    batch_size: int = 256
    """Transitions per task per update."""
    context_batch: int = 100
    """Context transitions per task per update, drawn uniformly from the task's data (Point-robot: 1024)."""



def check(model: Any) -> None:
    """No prompt regulariser: CORRO and CSRO condition on a context of transitions, not a prompt."""
    if model.reg != "none":
        raise ConfigError(f"model.reg={model.reg} regularises a decision transformer's prompt, but "
                          f"model.variant={model.variant} has none; set model.reg=none")


CHANCE_MARGIN = 0.02
"""A contrastive loss within this fraction of chance, ln(1 + negatives), counts as at chance."""
TAIL_FRACTION = 0.1
"""The encoder stage's final loss is the mean of its logged losses over this last fraction of its steps."""


def encoder_final_loss(metrics: list[dict[str, Any]], steps: int) -> float | None:
    """The mean ``contrastive_loss`` of CORRO's ``encoder`` stage over its last :data:`TAIL_FRACTION` of steps
    (at least its last logged record); None when the metrics hold no such record."""
    recs = [r for r in metrics if r.get("stage") == "encoder" and isinstance(r.get("contrastive_loss"), (int, float))
            and isinstance(r.get("stage_step"), (int, float))]
    if not recs:
        return None
    last = max(int(r["stage_step"]) for r in recs)
    tail = [float(r["contrastive_loss"]) for r in recs if int(r["stage_step"]) > last - TAIL_FRACTION * steps]
    return sum(tail) / len(tail)


def corro_caveats(cfg: Any, metrics: list[dict[str, Any]]) -> list[str]:
    """CORRO whose encoder ended at chance: its final contrastive loss (:func:`encoder_final_loss`) within
    :data:`CHANCE_MARGIN` of ln(1 + ``negatives_n``), the loss of codes that cannot tell a positive from the
    negatives. Its task vector then carries no task, and the actor-critic learns a task-blind policy."""
    c = cfg.model.corro
    final = encoder_final_loss(metrics, int(c.encoder_steps))
    chance = math.log(1 + int(c.negatives_n))
    if final is None or final < (1 - CHANCE_MARGIN) * chance:
        return []
    fix = "raise model.corro.encoder_steps"
    if c.inputs == "raw":  # measured: raw Cheetah inputs keep any negatives at chance
        fix += ("; on inputs of several units (MuJoCo states) try model.corro.inputs=standardised with "
                "model.corro.negatives=reward (benchmarks/corro_negatives.py)")
    return [f"CORRO's encoder ended at chance: contrastive loss {final:.3f} over its last "
            f"{TAIL_FRACTION:.0%} of model.corro.encoder_steps={c.encoder_steps} against ln(1 + "
            f"{c.negatives_n}) = {chance:.3f}, so its task vector tells no task apart ({fix})"]
