# The Cheetah-vel half of configs/sweeps/cheetah_dir_cpu_context.yaml (same runs folder and results folder).
# Cheetah-vel's meta-batch is 16 of its training tasks (Cheetah-dir has 2), so an update costs more: the step
# counts below are measured on the Cheetah-vel data (benchmarks/context_rl_speed.py: CORRO 4.85 updates/s,
# CSRO 1.05, one thread) to make a cell cost about a Prompt-DT cell (~470 s of training).
#   SWEEP=configs/sweeps/cheetah_vel_cpu_context.yaml benchmarks/cheetah_study.sh
extends: cheetah_cpu_r2.yaml
name: cheetah-cpu-context
# actions=env: the env's own action units, as these cells ran (before model.<method>.actions; on a [-1, 1] box
# the same as the default unit)
methods:
  corro: [model.backbone.kind=scratch, model.variant=corro, model.reg=none, model.corro.actions=env, train.steps=2000,
          model.corro.cvae_steps=2000, model.corro.encoder_steps=2000]
  csro: [model.backbone.kind=scratch, model.variant=csro, model.reg=none, model.csro.actions=env, train.steps=500]
grid:
  family: [cheetah_vel]
  train.seed: [0, 1, 2]
  train.ratio: [1.0, 0.1]
  method: [corro, csro]
