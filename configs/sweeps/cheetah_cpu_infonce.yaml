# The Cheetah study's optional arm: LPDT with InfoNCE prompt regularisation, the study's LPDT cells (both families,
# ratios 1.0 and 0.1, 3 training seeds) with `model.reg=infonce`, beside the study of
# configs/sweeps/cheetah_cpu.yaml. It extends that file (its settings, its `lpdt-infonce` method, its
# name, so its runs land in runs/cheetah-cpu/ and `lpdt report --runs-dir results/cheetah-cpu` shows
# them beside the other methods) and only sets the grid. `--list` shows which cells have run
# (9 of 12 so far: Cheetah-vel at ratio 0.1 has not; docs/results.md reports them).
# Cost per cell on one torch thread (two at a time): Cheetah-dir ~17 min of training plus ~4 min of
# evaluation; Cheetah-vel ~50 min plus ~10 min.
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/cheetah_cpu_infonce.yaml [sweep.only=family=cheetah_dir,train.seed=0]
extends: cheetah_cpu.yaml
grid:
  family: [cheetah_dir, cheetah_vel]
  train.seed: [0, 1, 2]
  train.ratio: [1.0, 0.1]
  method: [lpdt-infonce]
