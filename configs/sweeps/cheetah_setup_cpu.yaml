# The fair test's set-up probe: before the return-against-budget study picks its LPDT
# set-up, two choices the references never faced, measured at round two's budget on the family of the paper's
# largest effect. LPDT-Classifier on Cheetah-dir at ratio 0.1 (SmolLM2-135M's first 2 layers, LoRA r 64),
# 2,000 steps, 20 episodes x 3 eval seeds, targets 700 (here) and 1500 (benchmarks/cheetah_study.sh), 3 seeds:
#   - model.backbone.final_norm=drop: the slice's heads read layer 2's residual stream, not SmolLM2's final
#     RMSNorm (trained for layer 30's output);
#   - model.backbone.lm_dropout=0.1: attention and residual dropout inside the LM, GPT-2's 0.1 (both
#     references train with it; SmolLM2's own config has none);
#   - both.
# It extends round two under the same name, so its plain lpdt-classifier cells ARE round two's (committed under
# results/cheetah-cpu-r2/, done), and the three arms are new cells beside them in runs/cheetah-cpu-r2.
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/cheetah_setup_cpu.yaml --list runs_dir=results   # what is left
#   SWEEP=configs/sweeps/cheetah_setup_cpu.yaml benchmarks/cheetah_study.sh "sweep.only=train.seed=0"
extends: cheetah_cpu_r2.yaml
name: cheetah-cpu-r2
methods:
  lpdt-classifier-nonorm: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m,
                           model.backbone.n_layers_keep=2, model.backbone.init=pretrained,
                           model.backbone.finetune=lora, model.backbone.lora_r=64, model.backbone.lora_alpha=128,
                           model.reg=classifier, model.backbone.final_norm=drop]
  lpdt-classifier-lmdrop: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m,
                           model.backbone.n_layers_keep=2, model.backbone.init=pretrained,
                           model.backbone.finetune=lora, model.backbone.lora_r=64, model.backbone.lora_alpha=128,
                           model.reg=classifier, model.backbone.lm_dropout=0.1]
  lpdt-classifier-nonorm-lmdrop: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m,
                                  model.backbone.n_layers_keep=2, model.backbone.init=pretrained,
                                  model.backbone.finetune=lora, model.backbone.lora_r=64,
                                  model.backbone.lora_alpha=128, model.reg=classifier,
                                  model.backbone.final_norm=drop, model.backbone.lm_dropout=0.1]
grid:
  family: [cheetah_dir]
  train.seed: [0, 1, 2]
  train.ratio: [0.1]
  method: [lpdt-classifier, lpdt-classifier-nonorm, lpdt-classifier-lmdrop, lpdt-classifier-nonorm-lmdrop]
# two cells at a time, one torch thread each (the process pool gives each worker cores // workers)
sweep: {executor: process, workers: 2}
