# The fair test's tuning grid, Cheetah-vel at full data: one budget for every method.
# Prompt-DT and LPDT-Classifier on fidelity round two's set-up and budget (configs/sweeps/cheetah_cpu_r2.yaml:
# 2,000 steps, batch 8 x 2 tasks, SmolLM2-135M's first 2 layers, LoRA r 64), each at every learning rate x
# warm-up of the grid, 3 training seeds. Cheetah-vel's 5 test tasks are not training tasks: each run trains on
# 40 of the 45 training tasks and is scored on the 5 held out (tasks 4, 13, 22, 31, 40), at evaluation seeds
# 100-102, 20 episodes each; the test tasks are never seen. `lpdt tune` picks per method the best mean over training seeds and writes
# runs/tune-cheetah-vel-cpu/tune.json (results/... for the committed copy: runs_dir=results).
#   OMP_NUM_THREADS=1 lpdt tune -c configs/sweeps/tune_cheetah_vel_cpu.yaml            # train, then pick
#   lpdt tune -c configs/sweeps/tune_cheetah_vel_cpu.yaml --pick runs_dir=results      # pick from the committed cells
# Cost, one torch thread, two cells at a time: ~60 min an LPDT cell, ~20 min a Prompt-DT cell (round two's).
# Precision: bf16 where the CPU has avx512_bf16 (train.amp=fast; on round two's LPDT cell 2.4x the fp32 step
# rate, its loss curve within 3 % and its return within the fp32 seeds' spread: docs/results.md), fp32 elsewhere.
extends: cheetah_cpu_r2.yaml
name: tune-cheetah-vel-cpu
overrides:   # cheetah_cpu_r2.yaml's, in the precision above
  - data_dir=data/cpu-study
  - train.quality=expert
  - train.steps=2000
  - train.warmup_steps=200
  - train.lr=1.0e-3
  - train.log_every=50
  - train.ckpt_every=500
  - train.eval_every=500
  - train.amp=fast
  - eval.curve_episodes=5
  - eval.episodes=20
  - eval.seeds=[0,1,2]
tune:
  grid:
    train.lr: [1.0e-4, 3.0e-4, 1.0e-3]
    train.warmup_steps: [200, 2000]
  holdout: 5
  seeds: [100, 101, 102]
grid:
  family: [cheetah_vel]
  train.ratio: [1.0]
  train.seed: [0, 1, 2]
  method: [prompt-dt, lpdt-classifier]
sweep: {executor: process, workers: 2}
