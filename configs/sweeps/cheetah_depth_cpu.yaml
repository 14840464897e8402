# The depth probe: is "LPDT does not beat Prompt-DT" a finding about LPDT or about a 2-layer slice of the LM?
# LPDT-Classifier on Cheetah-dir with SmolLM2-135M's first 2, 8 and all 30 layers (LoRA), and the random-init
# control (same 8-layer architecture, random weights, full fine-tune), at round two's budget (2,000 steps,
# batch 8 x 2, 20 episodes x 3 eval seeds, targets 700 and 1500), ratios 1.0 and 0.1, 3 training seeds.
# It extends round two under the same name, so it shares its runs folder: the 2-layer cells ARE round two's
# LPDT-Classifier cells (same config, same names; committed under results/cheetah-cpu-r2/, they count as done),
# and Prompt-DT's band is round two's Prompt-DT cells beside them.
# Cost first (benchmarks/depth_cost.py: step time per depth x threads x bf16 autocast), then, resumable:
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/cheetah_depth_cpu.yaml --list runs_dir=results   # what is left
#   SWEEP=configs/sweeps/cheetah_depth_cpu.yaml benchmarks/cheetah_study.sh "sweep.only=method=lpdt-classifier-l8|random-init-l8"
#   SWEEP=configs/sweeps/cheetah_depth_cpu.yaml benchmarks/cheetah_study.sh "sweep.only=method=lpdt-classifier-l30,train.seed=0|1"
extends: cheetah_cpu_r2.yaml
name: cheetah-cpu-r2
methods:
  lpdt-classifier-l8: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=8,
                       model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
                       model.backbone.lora_alpha=128, model.reg=classifier]
  lpdt-classifier-l30: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=null,
                        model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
                        model.backbone.lora_alpha=128, model.reg=classifier]
  random-init-l8: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=8,
                   model.backbone.init=random, model.backbone.finetune=full, model.reg=classifier]
grid:
  family: [cheetah_dir]
  train.seed: [0, 1, 2]
  train.ratio: [1.0, 0.1]
  method: [lpdt-classifier, lpdt-classifier-l8, random-init-l8, lpdt-classifier-l30]
sweep: {executor: serial, workers: 1}
