# Issue 10's optional arm: LPDT with InfoNCE prompt regularisation on Cheetah-dir, ratio 1.0, 3 training
# seeds, beside the study of configs/sweeps/cheetah_cpu.yaml. It extends that file (its settings, its
# `lpdt-infonce` method, its name, so its runs land in runs/cheetah-cpu/ and
# `lpdt report --runs-dir results/cheetah-cpu` shows them beside the other methods) and only sets the grid.
# Cost: ~17 min of training plus ~4 min of evaluation per cell on one torch thread (two at a time).
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/cheetah_cpu_infonce.yaml [sweep.only=train.seed=0]
extends: cheetah_cpu.yaml
grid:
  family: [cheetah_dir]
  train.seed: [0, 1, 2]
  train.ratio: [1.0]
  method: [lpdt-infonce]
