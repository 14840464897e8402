# Smoke sweep: Point-robot, Prompt-DT vs LPDT (SmolLM2-135M, first layer, LoRA, classifier) × 2 seeds,
# tiny budgets (well under the paper's) so the whole sweep -> report path runs in a few minutes on
# 2 CPU cores. It checks the machinery, not the paper's claim.
#   lpdt sweep -c configs/sweeps/smoke.yaml
#   lpdt report --runs-dir runs/smoke
name: smoke
base: ../cpu/point_robot.yaml
collect: true
overrides:
  - data_dir=data/smoke          # its own tiny dataset, apart from data/point_robot
  - collect.sac_steps=400
  - collect.checkpoint_every=200
  - collect.episodes=10
  - collect.prompt_episodes=3
  - collect.checkpoint_eval_episodes=2
  - train.steps=30
  - train.warmup_steps=10
  - train.batch_per_task=1
  - train.log_every=10
  - train.ckpt_every=15
  - train.eval_every=15
  - eval.curve_episodes=2
  - eval.episodes=5
  - eval.seeds=[0,1]
methods:
  lpdt-classifier: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=1,
                    model.backbone.init=pretrained, model.backbone.finetune=lora, model.reg=classifier]
grid:
  method: [prompt-dt, lpdt-classifier]
  family: [point_robot]
  train.seed: [0, 1]
sweep: {executor: serial, workers: 1}
