"""The prompt decision transformers: Prompt-DT, every LPDT variant, Reinformer and Elastic DT.

One model family (:class:`~lpdt.methods.dt.prompt_dt.PromptDT` and its subclasses: ``reinformer.py``,
``edt.py``; the backbone under it is :mod:`lpdt.models.backbones`), the prompt regularisers
(``regularizers.py``) and losses (``losses.py``), the prompt batch sampler (``sampler.py``), the evaluation
policies (``policy.py``) and their exact KV-cached twins (``fast.py``), prompt selection
(``prompt_selection.py``), the Text-Embedding ablation's encoder (``text_embed.py``) and the learners
(``learner.py``).

Named methods (module docstring of :mod:`lpdt.methods`). The pre-training control comes in two forms
(docs/fidelity.md):

- ``random-init``: the same architecture from random weights, **fully fine-tuned**. The fair
  "same model without pre-training": every weight can adapt, as a scratch transformer's does.
- ``random-init-lora``: LoRA adapters on frozen random weights. Weaker by construction (a random
  frozen transformer with low-rank updates), kept as a named second control because it isolates
  "pre-trained frozen weights" from "any frozen weights" under the same trainable budget.
"""

from __future__ import annotations

from lpdt.registry import register, register_named

_LEARNERS = "lpdt.methods.dt.learner"

register("dt", f"{_LEARNERS}:DTLearner", family=__name__)
register("reinformer", f"{_LEARNERS}:ReinformerLearner", family=__name__)
register("edt", f"{_LEARNERS}:EDTLearner", family=__name__,
         eval_keys=("edt_lengths", "edt_length_step"))

_LM = ["model.backbone.kind=pretrained"]
_LORA = _LM + ["model.backbone.init=pretrained", "model.backbone.finetune=lora"]

for _name, _overrides in {
    "prompt-dt": ["model.backbone.kind=scratch", "model.reg=none"],
    "lpdt": _LORA + ["model.reg=none"],
    "lpdt-classifier": _LORA + ["model.reg=classifier"],
    "lpdt-infonce": _LORA + ["model.reg=infonce"],
    "random-init": _LM + ["model.backbone.init=random", "model.backbone.finetune=full", "model.reg=classifier"],
    "random-init-lora": _LM + ["model.backbone.init=random", "model.backbone.finetune=lora", "model.reg=classifier"],
    "prompt-rein": ["model.backbone.kind=scratch", "model.variant=reinformer", "model.reg=none"],
    "lpdt-rein": _LORA + ["model.variant=reinformer", "model.reg=classifier"],
    "lpdt-rein-infonce": _LORA + ["model.variant=reinformer", "model.reg=infonce"],
}.items():
    register_named(_name, _overrides, family=__name__)
