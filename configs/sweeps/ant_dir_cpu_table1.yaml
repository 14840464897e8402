# Ant-dir (45 training / 5 test directions, 200-step episodes) at the Cheetah study's CPU budget, for Table 1
# (configs/sweeps/table1_cpu.yaml): expert data from configs/cpu/ant_dir_data.yaml (multitask SAC in the goal
# frame, docs/results.md "Ant-dir data"), ratio 1.0, 2,000 steps (warm-up 200, lr 1e-3), batch 1 x 45 training
# directions, 20 episodes x 3 eval seeds on the 5 test directions, 3 training seeds; LPDT = SmolLM2-135M's
# first 2 layers, LoRA r 64 (round two's path); Meta-DT with a 2,000-step world model, the first 20 % of its
# steps without a prompt.
# Every method is evaluated at each test direction's best offline return (eval.target=dataset_max, Meta-DT's
# target): the CPU data return ~560 (best episodes 680-790) where the paper's reach ~1,500 (the family's
# target), and conditioning a DT far above everything it saw would measure the mismatch, not the method. `lpdt eval RUN
# eval.target=1500 eval.label=target1500` evaluates a finished cell at the family's target as well.
# CORRO and CSRO at their references' Ant values (PKU-RL/CORRO's Ant-dir CVAE 128 / latent 64; MoreanP/CSRO
# has no Ant-dir, its Ant-goal values: CLUB 50, BRAC alpha_0 500, context 512, meta-batch 10) and Cheetah-vel's
# step counts (CORRO 2,000 updates + 2,000 CVAE + 2,000 encoder steps, 1 % of the reference's; CSRO 500, 0.2 %),
# measured on these data at one torch thread beside a training cell (benchmarks/context_rl_speed.py: CORRO 4.86
# updates/s, ~440 s a cell; CSRO 1.30, ~390 s; docs/results.md).
#   lpdt sweep -c configs/sweeps/ant_dir_cpu_table1.yaml --list runs_dir=results
# It extends reach_cpu_table1.yaml for its methods only (the CPU LPDT of every Table 1 family); its own name,
# base, overrides and grid replace Reach's, and its CORRO/CSRO entries Reach's.
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/ant_dir_cpu_table1.yaml sweep.executor=serial "sweep.only=method=prompt-dt"
extends: reach_cpu_table1.yaml
name: ant-dir-cpu-table1
base: ../cpu/ant_dir_data.yaml
collect: true
overrides:
  - train.quality=expert
  - train.steps=2000
  - train.warmup_steps=200
  - train.lr=1.0e-3
  - train.batch_per_task=1          # 45 sequences per step
  - train.log_every=50
  - train.ckpt_every=500
  - train.eval_every=500
  - eval.curve_episodes=5
  - eval.episodes=20
  - eval.seeds=[0,1,2]
  - eval.target=dataset_max
  - model.metadt.wm_steps=2000
  - model.metadt.no_prompt_steps=400
# actions=env: the env's own action units, as these cells ran (before model.<method>.actions; on a [-1, 1] box
# the same as the default unit)
methods:   # lpdt-classifier, lpdt-infonce, lpdt-rein, lpdt-rein-infonce: Reach's (SmolLM2's first 2 layers, LoRA r 64)
  corro: [model.backbone.kind=scratch, model.variant=corro, model.reg=none, model.corro.actions=env, model.corro.cvae_hidden=128,
          model.corro.cvae_latent=64, train.steps=2000, model.corro.cvae_steps=2000,
          model.corro.encoder_steps=2000]
  csro: [model.backbone.kind=scratch, model.variant=csro, model.reg=none, model.csro.actions=env, model.csro.club_weight=50,
         model.csro.penalty_init=500, model.csro.context_batch=512, model.csro.meta_batch=10, train.steps=500]
grid:
  family: [ant_dir]
  train.seed: [0, 1, 2]
  method: [prompt-dt, prompt-rein, corro, csro, meta-dt, lpdt-classifier, lpdt-infonce, lpdt-rein, lpdt-rein-infonce]
sweep: {executor: process, workers: 2}
