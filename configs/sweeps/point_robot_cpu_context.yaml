# The context-based baselines of Table 1, CORRO and CSRO, on Point-robot at CPU scale, beside the committed
# Prompt-DT, LPDT and Meta-DT cells of configs/sweeps/metadt_point_robot_cpu.yaml (results/metadt-point-robot-cpu/):
# the same data (data/cpu), tasks, training seeds and evaluation (it extends that sweep; Meta-DT's options do
# not reach these cells). Each method at its reference's Point-robot values (configs/cpu/point_robot_corro.yaml,
# point_robot_csro.yaml): CORRO SAC 64 x 64; CSRO plain SAC (no BRAC penalty), reward scale 100, discount 0.9,
# CLUB weight 25, context batch 1024. Steps by measurement (benchmarks/context_rl_speed.py, one torch thread on a
# loaded 2-core VM): CORRO 11.9 updates/s -> 2000 updates + 1000 CVAE + 1000 encoder steps, ~190 s (1 % of the
# reference's 200k); CSRO 0.57 updates/s at its reference batch (16 tasks x 1024 context transitions) -> 300
# updates, ~9 min, 0.5 % of its 65k: a Prompt-DT cell here trains in ~2 min, an LPDT cell in ~9.
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/point_robot_cpu_context.yaml
#   lpdt report --runs-dir results/metadt-point-robot-cpu results/point-robot-cpu-context --table all
extends: metadt_point_robot_cpu.yaml
name: point-robot-cpu-context
overrides:   # metadt_point_robot_cpu.yaml's, without its pins of the pre-round-two DT behaviour
  - runs_dir=runs/cpu
  - data_dir=data/cpu
  - train.steps=500
  - train.warmup_steps=50
  - train.lr=1.0e-3
  - train.batch_per_task=1
  - train.eval_every=250
  - eval.episodes=20
  - eval.seeds=[0,1,2]
  - model.metadt.wm_steps=1000
  - model.metadt.wm_batch_size=128
  - model.metadt.no_prompt_steps=100
# actions=env: the env's own action units, as these cells ran (before model.<method>.actions; on a [-1, 1] box
# the same as the default unit)
methods:
  corro: [model.backbone.kind=scratch, model.variant=corro, model.reg=none, model.corro.actions=env, train.steps=2000,
          "model.corro.hidden=[64,64]", model.corro.cvae_steps=1000, model.corro.encoder_steps=1000]
  csro: [model.backbone.kind=scratch, model.variant=csro, model.reg=none, model.csro.actions=env, train.steps=300, model.csro.club_weight=25,
         model.csro.brac=false, model.csro.reward_scale=100, model.csro.gamma=0.9, model.csro.context_batch=1024]
grid:
  family: [point_robot]
  train.seed: [0, 1, 2]
  method: [corro, csro]
sweep: {executor: process, workers: 2}
