# Table 2 at the paper's scale: LPDT (GPT-2 + LoRA) without a prompt regulariser, with the
# classifier and with InfoNCE (λ 0.1, τ 1), on the MuJoCo families, 3 training seeds (a GPU).
#   lpdt sweep -c configs/sweeps/table2_paper.yaml
name: table2-paper
collect: true
overrides: [collect.checkpoint_every=10000, collect.checkpoint_eval_episodes=5]
methods:
  lpdt: [model.backbone.kind=pretrained, model.backbone.lm=gpt2, model.backbone.finetune=lora, model.reg=none]
  lpdt-classifier: [model.backbone.kind=pretrained, model.backbone.lm=gpt2, model.backbone.finetune=lora, model.reg=classifier]
  lpdt-infonce: [model.backbone.kind=pretrained, model.backbone.lm=gpt2, model.backbone.finetune=lora, model.reg=infonce]
family_overrides:
  cheetah_vel: [collect.learning_starts=2000]
  cheetah_dir: [collect.learning_starts=10000]
  ant_dir: [collect.learning_starts=2000]
base: ../paper/cheetah_vel.yaml
grid:
  method: [lpdt, lpdt-classifier, lpdt-infonce]
  family: [cheetah_vel, cheetah_dir, ant_dir]
  train.seed: [0, 1, 2]
sweep: {executor: process, workers: 1}
