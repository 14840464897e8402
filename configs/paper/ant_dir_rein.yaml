# LPDT-Rein (paper §3.4, Tables 1/4/6) on ant_dir: Reinformer tokens (s, R, a), return predicted at
# the state token with the expectile loss (m 0.99, η 1), action read at the return token; at
# inference the model predicts the return first and conditions the action on it. GPT-2 backbone
# with LoRA on q/k/v, classifier prompt regularisation (λ 0.1).
#   Prompt-Rein (the scratch baseline):  model.backbone.kind=scratch model.reg=none
#   LPDT-Rein-InfoNCE:                   model.reg=infonce
#   DT-style fixed target at inference:  lpdt eval RUN eval.rein_inference=target (same trained run)
#   other families (same settings):      family=cheetah_dir | cheetah_vel
# Needs a GPU and the hub (or a local GPT-2 folder).
family: ant_dir
collect:
  backend: ensemble
  sac_steps: null          # the family's paper setting (point_robot 2,000; MuJoCo 500k)
  checkpoint_every: 10000  # 50 checkpoints of 500k steps, each scored to pick medium/expert
  episodes: 100
  prompt_episodes: 5
model:
  variant: reinformer
  context_len: 20          # K
  prompt_len: 5            # K*
  expectile: 0.99          # m
  return_weight: 1.0       # η
  reg: classifier
  reg_weight: 0.1
  reg_hidden: 128
  infonce_temperature: 1.0
  backbone:
    kind: pretrained
    lm: gpt2
    init: pretrained
    finetune: lora
    lora_r: 16
    lora_alpha: 32
    lora_dropout: 0.1
train:
  quality: expert
  steps: 50000
  batch_per_task: 8
  lr: 1.0e-4
  weight_decay: 1.0e-4
  warmup_steps: 10000
  grad_clip: 0.25
  amp: auto                # bf16 autocast on CUDA
  ckpt_every: 5000
eval:
  episodes: 20
  seeds: [0, 1, 2]
  rein_inference: predicted  # condition the action on the model's own predicted return
