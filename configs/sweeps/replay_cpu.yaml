# One Table 1 per data quality: the replay-data cells (docs/fidelity.md, "replay"; collect.replay=all) of
# Point-robot (Prompt-DT, LPDT-Classifier, CORRO, CORRO with standardised codes, CSRO), Cheetah-dir (Prompt-DT,
# LPDT-Classifier, CORRO, CSRO) and Cheetah-vel (CORRO, CSRO), 3 training seeds each; the expert-data Table 1 is
# configs/sweeps/table1_cpu.yaml. The report's Table 1 has one table per data quality, so both read side by side:
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/replay_cpu.yaml --list      # done / left, estimated cost
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/replay_cpu.yaml
#   lpdt report --runs-dir results/table1-cpu results/replay-point-robot-cpu results/replay-cheetah-cpu --table 1
name: replay-cpu
include:
  - replay_point_robot_cpu.yaml
  - {sweep: replay_cheetah_cpu.yaml, only: "family=cheetah_dir"}
  - {sweep: replay_cheetah_cpu.yaml, only: "family=cheetah_vel,method=corro"}
  - {sweep: replay_cheetah_cpu.yaml, only: "family=cheetah_vel,method=csro"}
sweep: {executor: process, workers: 2}
