"""Named methods: the override sets that turn one preset into each compared method.

One table for benchmarks, sweeps and docs, so "Prompt-DT vs LPDT vs its control" means the same
thing everywhere. Each method is a list of ``section.key=value`` overrides applied on top of a
preset; the LM (``model.backbone.lm``), its truncation and the training budget come from the preset.

The pre-training control comes in two forms (docs/fidelity.md):

- ``random-init``: the same architecture from random weights, **fully fine-tuned**. The fair
  "same model without pre-training": every weight can adapt, as a scratch transformer's does.
- ``random-init-lora``: LoRA adapters on frozen random weights. Weaker by construction (a random
  frozen transformer with low-rank updates), kept as a named second control because it isolates
  "pre-trained frozen weights" from "any frozen weights" under the same trainable budget.

Meta-DT (the paper's strongest Table 1 baseline, ``model.variant=metadt``): ``meta-dt`` (few-shot:
the complementary prompt from the test task's demonstrations), ``meta-dt-zero-shot`` (no prompt at
all) and ``lpdt-meta-dt`` (Meta-DT's world-model context on the pre-trained LM with LoRA); the
world-model stage runs inside ``lpdt train`` (docs/fidelity.md, "Meta-DT"). The three are evaluated at
each test task's highest offline return (``eval.target=dataset_max``), Meta-DT's target; a sweep's
``family_overrides`` target does not reach them, since a method's overrides come later.

CORRO (Yuan & Lu, ICML 2022) and CSRO (Gao et al., NeurIPS 2023), the context-based baselines of the
paper's Table 1: ``corro`` and ``csro`` (``model.variant=corro|csro``, options ``model.corro.*`` /
``model.csro.*``, docs/fidelity.md). Their few-shot context at test time is the test task's prompt episode.
"""

from __future__ import annotations

from lpdt.errors import ConfigError

_LM = ["model.backbone.kind=pretrained"]

METHODS: dict[str, list[str]] = {
    "prompt-dt": ["model.backbone.kind=scratch", "model.reg=none"],
    "lpdt": _LM + ["model.backbone.init=pretrained", "model.backbone.finetune=lora", "model.reg=none"],
    "lpdt-classifier": _LM + ["model.backbone.init=pretrained", "model.backbone.finetune=lora",
                              "model.reg=classifier"],
    "lpdt-infonce": _LM + ["model.backbone.init=pretrained", "model.backbone.finetune=lora", "model.reg=infonce"],
    "random-init": _LM + ["model.backbone.init=random", "model.backbone.finetune=full", "model.reg=classifier"],
    "random-init-lora": _LM + ["model.backbone.init=random", "model.backbone.finetune=lora",
                               "model.reg=classifier"],
    "prompt-rein": ["model.backbone.kind=scratch", "model.variant=reinformer", "model.reg=none"],
    "lpdt-rein": _LM + ["model.backbone.init=pretrained", "model.backbone.finetune=lora",
                        "model.variant=reinformer", "model.reg=classifier"],
    # Meta-DT (models/metadt.py): world-model stage, then the policy with z_t in every state token; evaluated
    # at each test task's best offline return, as Meta-DT's code does (eval.target=dataset_max)
    "meta-dt": ["model.backbone.kind=scratch", "model.variant=metadt", "model.reg=none",
                "model.metadt.prompt=complementary", "eval.target=dataset_max"],
    "meta-dt-zero-shot": ["model.backbone.kind=scratch", "model.variant=metadt", "model.reg=none",
                          "model.metadt.prompt=none", "eval.target=dataset_max"],
    "lpdt-meta-dt": _LM + ["model.backbone.init=pretrained", "model.backbone.finetune=lora", "model.variant=metadt",
                           "model.reg=none", "model.metadt.prompt=complementary", "eval.target=dataset_max"],
    # the context-based baselines of Table 1 (learners/corro.py, learners/csro.py): a task encoder over
    # transitions and an offline actor-critic; no sequence model (the backbone options do not apply)
    "corro": ["model.backbone.kind=scratch", "model.variant=corro", "model.reg=none"],
    "csro": ["model.backbone.kind=scratch", "model.variant=csro", "model.reg=none"],
}
"""Method name -> overrides."""


def method_overrides(name: str) -> list[str]:
    """The overrides of method ``name``; an unknown name is a ConfigError listing the known ones."""
    if name not in METHODS:
        raise ConfigError(f"unknown method {name!r}; known methods: {', '.join(METHODS)}")
    return list(METHODS[name])
