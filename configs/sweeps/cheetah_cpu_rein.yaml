# Prompt-Rein (Reinformer's max-return sequence modelling with a prompt; Table 1's row) on both Cheetah
# families at ratio 1.0, on round two's path and budget: its cells sit beside round two's under the same
# name (runs/cheetah-cpu-r2, results/cheetah-cpu-r2), so the Cheetah columns of Table 1 are one folder.
#   lpdt sweep -c configs/sweeps/cheetah_cpu_rein.yaml --list runs_dir=results
extends: cheetah_cpu_r2.yaml
name: cheetah-cpu-r2
grid:
  family: [cheetah_dir, cheetah_vel]
  train.seed: [0, 1, 2]
  train.ratio: [1.0]
  method: [prompt-rein]
