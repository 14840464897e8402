# The pre-training control of configs/cpu/point_robot_lpdt.yaml: the same truncated SmolLM2
# architecture from random weights, FULLY fine-tuned (every weight adapts, as a scratch
# transformer's does): "the same model without pre-training". LoRA on frozen random weights is
# the weaker second control: model.backbone.finetune=lora (method random-init-lora, lpdt.methods).
#   lpdt train -c configs/cpu/point_robot_random_init.yaml --eval
family: point_robot
collect:
  backend: ensemble
  sac_steps: 2000
  checkpoint_every: 200
  episodes: 100
  prompt_episodes: 5
model:
  reg: classifier
  reg_weight: 0.1
  backbone:
    kind: pretrained
    lm: smollm2-135m
    n_layers_keep: 1
    init: random
    finetune: full
train:
  quality: expert
  steps: 400
  batch_per_task: 1
  warmup_steps: 40
  lr: 1.0e-3
  ckpt_every: 400
eval:
  episodes: 20
  seeds: [0, 1, 2]
