# train.amp=fast's check: fidelity round two's LPDT-Classifier cell (Cheetah-dir, ratio 0.1,
# seed 0; configs/sweeps/cheetah_cpu_r2.yaml) trained again with bf16 autocast where the CPU has avx512_bf16, to
# compare its loss curve and return with the committed fp32 seeds (docs/results.md, "bf16 on the round-two cell");
# and the same cell with its attention in float32 inside the bf16 step (train.amp_attention=fp32, faster on a CPU:
# benchmarks/attention_precision.py), checked the same way.
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/amp_check_cpu.yaml --list runs_dir=results
extends: cheetah_cpu_r2.yaml
name: amp-check-cpu
overrides:   # cheetah_cpu_r2.yaml's, with train.amp=fast
  - data_dir=data/cpu-study
  - train.quality=expert
  - train.steps=2000
  - train.warmup_steps=200
  - train.lr=1.0e-3
  - train.log_every=50
  - train.ckpt_every=500
  - train.eval_every=500
  - eval.curve_episodes=5
  - eval.episodes=20
  - eval.seeds=[0,1,2]
  - train.amp=fast
grid:
  family: [cheetah_dir]
  train.seed: [0]
  train.ratio: [0.1]
  method: [lpdt-classifier]
  train.amp_attention: [autocast, fp32]
sweep: {executor: serial}
