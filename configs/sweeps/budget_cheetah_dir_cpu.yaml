# Return against training budget: the experiment that says whether LPDT's deficit at 2,000
# steps is budget or set-up. Cheetah-dir at 10 % of the data (the paper's largest effect: LPDT-Classifier 750.9
# against Prompt-DT 193.7), Prompt-DT and LPDT-Classifier each at its tuned learning rate and warm-up (the picks of
# configs/sweeps/tune_cheetah_dir_cpu.yaml, `tuned:` below: this file loads once they are committed), the
# paper's batch (8 sequences per task), 20,000 steps, 3 training seeds. Full evaluations (20 episodes x eval
# seeds 0-2, target 700) of the checkpoints at steps 2,000, 5,000 and 10,000 (eval.steps) and at 20,000 (the
# cell's own), cheap return checks every 1,000 (train.eval_every); benchmarks/fair_test.sh adds target 1500 at
# each. Checkpoints every 500 steps: a stopped cell resumes. bf16 where the CPU has avx512_bf16 (train.amp=fast,
# checked against the fp32 round-two cell in docs/results.md), float32 elsewhere; run.json records which. Inside
# a bf16 step the attention runs in float32 (train.amp_attention=fp32: 1.16x faster on this CPU; on the round-two
# cell the same loss curve within 1.3 % and return 729.9 against bf16's 728.9, docs/results.md).
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/budget_cheetah_dir_cpu.yaml --list runs_dir=results
#   benchmarks/fair_test.sh budget
#   lpdt report --runs-dir results/budget-cheetah-dir-cpu --table budget --plots docs/img/budget-cheetah-dir-cpu
extends: cheetah_cpu_r2.yaml
name: budget-cheetah-dir-cpu
tuned: ../../results/tune-cheetah-dir-cpu/tune.json
overrides:
  - data_dir=data/cpu-study
  - train.quality=expert
  - train.steps=20000
  - train.batch_per_task=8
  - train.log_every=50
  - train.ckpt_every=500
  - train.eval_every=1000
  - train.amp=fast
  - train.amp_attention=fp32
  - eval.curve_episodes=5
  - eval.episodes=20
  - eval.seeds=[0,1,2]
  - eval.steps=[2000,5000,10000]
grid:
  family: [cheetah_dir]
  train.ratio: [0.1]
  train.seed: [0, 1, 2]
  method: [prompt-dt, lpdt-classifier]
sweep: {executor: process, workers: 2}
