"""The context-based offline meta-RL baselines of the paper's Table 1: CORRO and CSRO.

CORRO (Yuan & Lu, ICML 2022; ``corro.py``, networks in ``corro_model.py``) and CSRO (Gao et al., NeurIPS 2023;
``csro.py``, networks in ``csro_model.py``) have no sequence model: a task encoder turns a context of transitions
into a task vector z and an offline actor-critic (``sac.py``) acts on ``cat(s, z)``. What they share — flat
transitions, contexts, the context sampler and the evaluation policy — is ``common.py``; their pre-training stages
run on :mod:`lpdt.learners.stage`. Options ``model.corro.*`` / ``model.csro.*`` (``config.py``,
docs/fidelity.md). Their few-shot context at test time is the test task's prompt episode (CSRO: or its own
exploration, ``eval.csro_context=own``). Named methods: ``corro``, ``csro``.
"""

from __future__ import annotations

from lpdt.methods.context.config import CORROConfig, CSROConfig, check, corro_caveats
from lpdt.registry import register, register_named

register("corro", "lpdt.methods.context.corro:CORROLearner", section="corro", options=CORROConfig, check=check,
         resume_keys=("model.corro.cvae_steps", "model.corro.encoder_steps", "model.corro.stage_log_every"),
         caveats=corro_caveats, family=__name__)
register("csro", "lpdt.methods.context.csro:CSROLearner", section="csro", options=CSROConfig, check=check,
         eval_keys=("csro_context", "csro_own_steps", "csro_explore_trajs"), family=__name__)

for _variant in ("corro", "csro"):
    register_named(_variant, ["model.backbone.kind=scratch", f"model.variant={_variant}", "model.reg=none"],
                   family=__name__)
