# Prompt-Rein (Reinformer's max-return sequence modelling with a prompt; Table 1's row), and LPDT-Rein with the
# classifier and with InfoNCE (SmolLM2's first 2 layers, LoRA r 64, as round two's LPDT), on both Cheetah
# families at ratio 1.0, on round two's path and budget: its cells sit beside round two's under the same
# name (runs/cheetah-cpu-r2, results/cheetah-cpu-r2), so the Cheetah columns of Table 1 are one folder.
#   lpdt sweep -c configs/sweeps/cheetah_cpu_rein.yaml --list runs_dir=results
extends: cheetah_cpu_r2.yaml
name: cheetah-cpu-r2
methods:
  lpdt-rein: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
              model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
              model.backbone.lora_alpha=128, model.variant=reinformer, model.reg=classifier]
  lpdt-rein-infonce: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                      model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
                      model.backbone.lora_alpha=128, model.variant=reinformer, model.reg=infonce]
grid:
  family: [cheetah_dir, cheetah_vel]
  train.seed: [0, 1, 2]
  train.ratio: [1.0]
  method: [prompt-rein, lpdt-rein, lpdt-rein-infonce]
