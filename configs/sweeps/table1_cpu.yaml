# Table 1 at CPU scale: methods × families on the MuJoCo/Point-robot families, 3 training seeds.
# Budgets are far below the paper's (configs/sweeps/table1_paper.yaml); LPDT uses the offline
# SmolLM2-135M truncated to its first 2 layers. Data per family come from its configs/cpu/ preset
# (collected first when missing). Expect hours on 2 cores; cells resume across sessions.
#   lpdt sweep -c configs/sweeps/table1_cpu.yaml [sweep.workers=2]
#   lpdt report --runs-dir runs/cpu/table1-cpu --table 1
name: table1-cpu
collect: true
overrides:
  - train.steps=2000
  - train.warmup_steps=200
  - train.lr=1.0e-3
  - train.batch_per_task=2
  - train.eval_every=500
  - eval.episodes=20
  - eval.seeds=[0,1,2]
methods:
  lpdt-classifier: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                    model.backbone.finetune=lora, model.reg=classifier]
  lpdt-infonce: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                 model.backbone.finetune=lora, model.reg=infonce]
  random-init: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                model.backbone.init=random, model.backbone.finetune=full, model.reg=classifier]
family_overrides:   # each family's CPU data preset
  point_robot: [data_dir=data/cpu, collect.sac_steps=2000, collect.checkpoint_every=200]
  cheetah_vel: [data_dir=data/cpu-100k, collect.sac_steps=100000, collect.checkpoint_every=10000, collect.learning_starts=2000]
  cheetah_dir: [data_dir=data/cpu-100k, collect.sac_steps=100000, collect.checkpoint_every=10000, collect.learning_starts=2000,
                eval.target=700]
  ant_dir: [data_dir=data/cpu-100k, collect.sac_steps=100000, collect.checkpoint_every=10000, collect.learning_starts=2000]
grid:
  method: [prompt-dt, lpdt-classifier, lpdt-infonce, random-init]
  family: [point_robot, cheetah_vel, cheetah_dir, ant_dir]
  train.seed: [0, 1, 2]
sweep: {executor: process, workers: 1}
