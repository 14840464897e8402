# One Table 1 per data quality: every method of the CPU Table 1's Point-robot cells again on SAC *replay* data —
# every training episode of each task's SAC (collect.replay=all, CORRO's saved buffer: the random warm-up to the
# last episode, in a seeded order so every ratio prefix spans training), the data CORRO and CSRO were built for
# (docs/fidelity.md, "replay"). Its own collection (data/cpu-replay: another data setting than data/cpu's).
# Prompt-DT and LPDT-Classifier at point_robot_cpu_table1.yaml's settings; CORRO and CSRO at their references'
# Point-robot values with actions in [-1, 1] (the default units) and larger budgets than Table 1's: CORRO's encoder
# 20,000 contrastive steps (its loss left chance on no Ant-dir cell at 2,000; ~2 min here), 10,000 SAC updates
# (5 % of the reference's 200k; ~14 min at 11.9 updates/s); CSRO 4,000 updates (6 % of 65k) with its encoder and
# CLUB in bf16 where the CPU has avx512_bf16 (train.amp=fast; ~0.4-0.5 s an update). train.steps is left out of a
# run's name, so a longer budget continues the same cells where their curves (train.eval_every) still climb: CSRO's
# cells ran 2,000 updates first and were trained on to 4,000 (their curves still climbed; docs/results.md).
# corro-std: CORRO with its codes standardised over the training tasks (model.corro.codes=standardised, a
# deliberate difference from the reference: benchmarks/context_oracle.py measured the unit codes' small scale as
# what keeps CORRO's SAC below the random policy on this data; docs/results.md).
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/replay_point_robot_cpu.yaml --list
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/replay_point_robot_cpu.yaml
#   lpdt report --runs-dir results/point-robot-cpu-table1 results/point-robot-cpu-context results/replay-point-robot-cpu --table 1
extends: point_robot_cpu_table1.yaml
name: replay-point-robot-cpu
overrides:   # point_robot_cpu_table1.yaml's, on the replay data
  - data_dir=data/cpu-replay
  - collect.replay=all
  - collect.qualities=[expert,replay]
  - train.quality=replay
  - train.steps=2000
  - train.warmup_steps=200
  - train.lr=1.0e-3
  - train.batch_per_task=1
  - train.log_every=50
  - train.ckpt_every=500
  - train.eval_every=500
  - eval.curve_episodes=5
  - eval.episodes=20
  - eval.seeds=[0,1,2]
methods:
  corro: [model.backbone.kind=scratch, model.variant=corro, model.reg=none, train.steps=10000, train.eval_every=1000,
          "model.corro.hidden=[64,64]", model.corro.cvae_steps=2000, model.corro.encoder_steps=20000,
          model.corro.stage_log_every=500]
  corro-std: [model.backbone.kind=scratch, model.variant=corro, model.reg=none, train.steps=10000, train.eval_every=1000,
              "model.corro.hidden=[64,64]", model.corro.cvae_steps=2000, model.corro.encoder_steps=20000,
              model.corro.stage_log_every=500, model.corro.codes=standardised]
  csro: [model.backbone.kind=scratch, model.variant=csro, model.reg=none, train.steps=4000, train.eval_every=250,
         train.amp=fast, model.csro.club_weight=25, model.csro.brac=false, model.csro.reward_scale=100,
         model.csro.gamma=0.9, model.csro.context_batch=1024]
grid:
  family: [point_robot]
  train.seed: [0, 1, 2]
  method: [prompt-dt, lpdt-classifier, corro, corro-std, csro]
sweep: {executor: process, workers: 2}
