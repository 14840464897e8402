# Table 1 at the paper's scale (a GPU, the hub's GPT-2): Prompt-DT, LPDT-Classifier, LPDT-InfoNCE,
# Prompt-Rein, LPDT-Rein × the five families × 3 training seeds, 50k steps of batch 8 per task.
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
family_overrides:   # each family's paper preset settings that differ from point_robot's
  cheetah_vel: [collect.learning_starts=2000, collect.checkpoint_every=10000, collect.checkpoint_eval_episodes=5]
  cheetah_dir: [collect.learning_starts=10000, collect.checkpoint_every=10000, collect.checkpoint_eval_episodes=5]
  ant_dir: [collect.learning_starts=2000, collect.checkpoint_every=10000, collect.checkpoint_eval_episodes=5]
  reach: [collect.lr=3.0e-5, collect.checkpoint_every=20000, collect.checkpoint_eval_episodes=5]
base: ../paper/point_robot.yaml
grid:
  method: [prompt-dt, lpdt-classifier, lpdt-infonce, prompt-rein, lpdt-rein]
  family: [point_robot, cheetah_vel, cheetah_dir, ant_dir, reach]
  train.seed: [0, 1, 2]
sweep: {executor: process, workers: 1}
