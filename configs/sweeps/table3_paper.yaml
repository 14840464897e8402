# Table 3 at the paper's scale: Prompt-DT vs LPDT-Classifier / LPDT-InfoNCE (GPT-2 + LoRA) at data
# ratios {1, .5, .1, .05, .01} on the MuJoCo families, 3 training seeds, 50k steps (a GPU).
#   lpdt sweep -c configs/sweeps/table3_paper.yaml
#   lpdt report --runs-dir runs/table3-paper --table 3
name: table3-paper
collect: true
overrides: [train.eval_every=5000, collect.checkpoint_every=10000, collect.checkpoint_eval_episodes=5]
methods:
  lpdt-classifier: [model.backbone.kind=pretrained, model.backbone.lm=gpt2, model.backbone.finetune=lora, model.reg=classifier]
  lpdt-infonce: [model.backbone.kind=pretrained, model.backbone.lm=gpt2, model.backbone.finetune=lora, model.reg=infonce]
family_overrides:
  cheetah_vel: [collect.learning_starts=2000]
  cheetah_dir: [collect.learning_starts=10000]
  ant_dir: [collect.learning_starts=2000]
base: ../paper/cheetah_vel.yaml
grid:
  method: [prompt-dt, lpdt-classifier, lpdt-infonce]
  family: [cheetah_vel, cheetah_dir, ant_dir]
  train.ratio: [1.0, 0.5, 0.1, 0.05, 0.01]
  train.seed: [0, 1, 2]
sweep: {executor: process, workers: 1}
