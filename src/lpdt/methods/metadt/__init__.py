"""Meta-DT (Wang et al., NeurIPS 2024; ``model.variant=metadt``), built on the DT family.

A world model (``model.py``: a context encoder giving a task representation z_t per step, and reward /
next-state decoders) is trained first, inside the run (``worldmodel.py``, a stage of
:mod:`lpdt.learners.stage`); then the policy, a prompt DT whose state tokens are fused with z_t
(``model.py``), trains on batches with transition histories (``sampler.py``) and a complementary prompt — the
segment of a demonstration where the world model errs most; at test time (``policy.py``) from the test task's
demonstrations or the agent's own prompt-free episodes. Options ``model.metadt.*`` (``config.py``).

Named methods: ``meta-dt`` (few-shot: the complementary prompt from the test task's demonstrations),
``meta-dt-zero-shot`` (no prompt at all) and ``lpdt-meta-dt`` (Meta-DT's world-model context on the pre-trained
LM with LoRA). The three are evaluated at each test task's highest offline return (``eval.target=dataset_max``),
Meta-DT's target; a sweep's ``family_overrides`` target does not reach them, since a method's overrides come later.
"""

from __future__ import annotations

from lpdt.methods.metadt.config import MetaDTConfig, check
from lpdt.registry import register, register_named

register("metadt", "lpdt.methods.metadt.learner:MetaDTLearner", section="metadt", options=MetaDTConfig,
         check=check, eval_keys=("metadt_prompt_source", "metadt_own_episodes"),
         resume_keys=("model.metadt.wm_steps", "model.metadt.wm_log_every"), family=__name__)

_FEW_SHOT = ["model.variant=metadt", "model.reg=none", "model.metadt.prompt=complementary", "eval.target=dataset_max"]
for _name, _overrides in {
    "meta-dt": ["model.backbone.kind=scratch", *_FEW_SHOT],
    "meta-dt-zero-shot": ["model.backbone.kind=scratch", "model.variant=metadt", "model.reg=none",
                          "model.metadt.prompt=none", "eval.target=dataset_max"],
    "lpdt-meta-dt": ["model.backbone.kind=pretrained", "model.backbone.init=pretrained", "model.backbone.finetune=lora",
                     *_FEW_SHOT],
}.items():
    register_named(_name, _overrides, family=__name__)
