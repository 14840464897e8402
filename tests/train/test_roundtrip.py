"""Save -> load gives the trained model back exactly, for every model variant (one tester).

The model trained in memory (``loop.fit``) and the one rebuilt from its run folder
(``loop.load_run``: config + checkpoint) must give bit-identical outputs; a freshly
initialised model must not (so the comparison can fail).
"""

import pytest
import torch
from safetensors.torch import load_file

import lpdt.train.loop as loop
from lpdt.runs import load_run
from lpdt.runs.checkpoint import find_checkpoint
from tests.train.test_loop import tiny_cfg

VARIANTS = {
    "prompt-dt": [],
    "prompt-dt-classifier": ["model.reg=classifier"],
    "prompt-dt-infonce": ["model.reg=infonce"],
    "lpdt-gpt2-lora-classifier": ["@gpt2", "model.backbone.finetune=lora", "model.reg=classifier"],
    "lpdt-llama-lora-infonce": ["@llama", "model.backbone.finetune=lora", "model.reg=infonce"],
    "lpdt-gpt2-full": ["@gpt2", "model.backbone.finetune=full"],
    "lpdt-llama-frozen": ["@llama", "model.backbone.finetune=frozen", "model.reg=classifier"],
    "random-init-gpt2-full": ["@gpt2", "model.backbone.init=random", "model.backbone.finetune=full"],
    "prompt-rein": ["model.variant=reinformer"],
    "lpdt-rein-gpt2-lora": ["@gpt2", "model.variant=reinformer", "model.reg=classifier"],
    "prompt-edt": ["model.variant=edt", "model.reg=infonce"],
    "text-embedding": ["model.prompt_embed=text", "@text"],
    "text-embedding-rein": ["model.variant=reinformer", "model.prompt_embed=text", "@text"],
    # Meta-DT zero-shot (no prompt: a fresh sampler needs no world-model scores; the few-shot round trip,
    # whose sampler does, is tests/train/test_metadt.py)
    "meta-dt-zero-shot": ["model.variant=metadt", "model.metadt.prompt=none", "model.metadt.wm_steps=2"],
    "lpdt-meta-dt-llama-zero-shot": ["@llama", "model.variant=metadt", "model.metadt.prompt=none",
                                     "model.metadt.wm_steps=2"],
}


def _overrides(extra, lm_dirs):
    out = []
    for o in extra:
        if o in ("@gpt2", "@llama"):
            out += ["model.backbone.kind=pretrained", f"model.backbone.lm={lm_dirs[o[1:]]}"]
        elif o == "@text":
            out += [f"model.text_lm={lm_dirs['gpt2']}"]
        else:
            out.append(o)
    return out


@pytest.mark.parametrize("name", list(VARIANTS))
def test_trained_model_equals_reloaded_model(tmp_path, fake_data, lm_dirs, name):
    cfg = tiny_cfg(tmp_path, "train.steps=3", "train.lr=1e-2", *_overrides(VARIANTS[name], lm_dirs))
    run, live = loop.fit(cfg, progress=False)
    live.eval()
    reloaded, saved_cfg, info = load_run(run)
    sampler, _ = loop.make_sampler(saved_cfg)
    batch = sampler.sample_torch()
    with torch.no_grad():
        a, b = live(batch), reloaded(batch)
        fresh = loop.build_model(saved_cfg, info).eval()(batch)
    assert a.keys() == b.keys() and "action" in a
    for k in a:
        torch.testing.assert_close(b[k], a[k], rtol=0, atol=0, msg=f"{name}: output {k} differs after reload")
    assert not torch.equal(a["action"], fresh["action"]), "training changed nothing: the test could not fail"
    stored = load_file(str(find_checkpoint(run) / "model.safetensors"))
    frozen = {n for n, p in live.named_parameters() if not p.requires_grad and n.startswith("backbone.")}
    assert not frozen & set(stored), "frozen LM weights must be rebuilt, not stored"
