# Table 1 at the paper's scale (a GPU, the hub's GPT-2): Prompt-DT, Prompt-Rein, CORRO, CSRO, Meta-DT,
# LPDT-Classifier, LPDT-InfoNCE and LPDT-Rein × the five families × 3 training seeds; the DT family at 50k steps
# of batch 8 per task, Meta-DT, CORRO and CSRO each at its own paper preset per family
# (configs/paper/<family>_{metadt,corro,csro}.yaml: their references' learning rates, steps and stage sizes).
# `--list` estimates a cell's cost only from finished cells at the same size (none yet: no GPU run so far).
#   lpdt sweep -c configs/sweeps/table1_paper.yaml [sweep.executor=ray sweep.ray_address=auto]
#   lpdt report --runs-dir runs/table1-paper --table 1
name: table1-paper
collect: true
overrides: [train.eval_every=5000]
methods:
  lpdt-classifier: [model.backbone.kind=pretrained, model.backbone.lm=gpt2, model.backbone.finetune=lora,
                    model.reg=classifier]
  lpdt-infonce: [model.backbone.kind=pretrained, model.backbone.lm=gpt2, model.backbone.finetune=lora,
                 model.reg=infonce]
  lpdt-rein: [model.backbone.kind=pretrained, model.backbone.lm=gpt2, model.backbone.finetune=lora,
              model.variant=reinformer, model.reg=classifier]
  # the baselines whose reference settings differ per family run at their own paper presets (Meta-DT's
  # learning rate, steps and world model; CORRO's and CSRO's stage sizes and weights), each with its named
  # method's overrides (lpdt.methods)
  meta-dt: {preset: "../paper/{family}_metadt.yaml"}
  corro: {preset: "../paper/{family}_corro.yaml"}
  csro: {preset: "../paper/{family}_csro.yaml"}
family_overrides:   # each family's paper preset settings that differ from point_robot's
  cheetah_vel: [collect.learning_starts=2000, collect.checkpoint_every=10000, collect.checkpoint_eval_episodes=5]
  cheetah_dir: [collect.learning_starts=10000, collect.checkpoint_every=10000, collect.checkpoint_eval_episodes=5]
  ant_dir: [collect.learning_starts=2000, collect.checkpoint_every=10000, collect.checkpoint_eval_episodes=5]
  reach: [collect.lr=3.0e-5, collect.checkpoint_every=20000, collect.checkpoint_eval_episodes=5]
base: ../paper/point_robot.yaml
grid:
  method: [prompt-dt, prompt-rein, corro, csro, meta-dt, lpdt-classifier, lpdt-infonce, lpdt-rein]
  family: [point_robot, cheetah_vel, cheetah_dir, ant_dir, reach]
  train.seed: [0, 1, 2]
sweep: {executor: process, workers: 1}
