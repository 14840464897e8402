# Table 3 at CPU scale: data efficiency. Prompt-DT vs LPDT-Classifier at data ratios
# {1, .5, .1, .05, .01} (nested subsets of each task's episodes), 3 training seeds, on Point-robot
# and Cheetah-dir (cheap families; eval target 700 fits Cheetah-dir's CPU data).
#   lpdt sweep -c configs/sweeps/table3_cpu.yaml
#   lpdt report --runs-dir runs/table3-cpu --table 3
name: table3-cpu
collect: true
overrides: [data_dir=data/cpu, train.steps=2000, train.warmup_steps=200, train.lr=1.0e-3, train.batch_per_task=2,
            train.eval_every=500, eval.episodes=20, "eval.seeds=[0,1,2]"]
methods:
  lpdt-classifier: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2, model.backbone.finetune=lora, model.reg=classifier]
family_overrides:
  cheetah_dir: [data_dir=data/cpu-100k, collect.sac_steps=100000, collect.checkpoint_every=10000, collect.learning_starts=2000, eval.target=700]
base: ../cpu/point_robot.yaml
grid:
  method: [prompt-dt, lpdt-classifier]
  family: [point_robot, cheetah_dir]
  train.ratio: [1.0, 0.5, 0.1, 0.05, 0.01]
  train.seed: [0, 1, 2]
sweep: {executor: process, workers: 1}
