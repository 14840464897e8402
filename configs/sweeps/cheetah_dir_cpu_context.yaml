# The context-based baselines of Table 1, CORRO and CSRO, on Cheetah-dir at the Cheetah study's CPU budget,
# beside its committed Prompt-DT, LPDT and Meta-DT cells: the same data, tasks, ratios, training seeds and
# evaluation (it extends the round-two study), their own runs folder (runs/cheetah-cpu-context; small files
# exported to results/cheetah-cpu-context/). configs/sweeps/cheetah_vel_cpu_context.yaml is its Cheetah-vel half.
# Steps sized by measurement so a cell trains about as long as a Prompt-DT cell (~400 s at one torch thread, two
# cells at a time; benchmarks/context_rl_speed.py): CORRO 9.8 updates/s -> 3000 updates + 2000 CVAE + 2000
# encoder steps (1.5 % / 1 % of the reference's); CSRO 2.2 updates/s -> 1000 updates (1 % of 105k).
#   SWEEP=configs/sweeps/cheetah_dir_cpu_context.yaml benchmarks/cheetah_study.sh
extends: cheetah_cpu_r2.yaml
name: cheetah-cpu-context
# actions=env: the env's own action units, as these cells ran (before model.<method>.actions; on a [-1, 1] box
# the same as the default unit)
methods:
  corro: [model.backbone.kind=scratch, model.variant=corro, model.reg=none, model.corro.actions=env, train.steps=3000,
          model.corro.cvae_steps=2000, model.corro.encoder_steps=2000]
  csro: [model.backbone.kind=scratch, model.variant=csro, model.reg=none, model.csro.actions=env, train.steps=1000]
grid:
  family: [cheetah_dir]
  train.seed: [0, 1, 2]
  train.ratio: [1.0, 0.1]
  method: [corro, csro]
