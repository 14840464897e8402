# Table 1 at CPU scale: every method of the paper's Table 1 on the families whose CPU data presets are
# measured, at one budget (the Cheetah study's: expert data, ratio 1.0, 2,000 steps, 20 episodes x 3 eval
# seeds, 3 training seeds; LPDT = SmolLM2-135M's first 2 layers, LoRA). A sweep of the per-family study
# sweeps: each cell keeps the name and runs folder of its own study, so every cell already finished there
# (or committed under results/<study>/) counts as done, and only the rest is trained. CORRO and CSRO keep
# their studies' budgets (their updates are not a DT's steps).
# Ant-dir and Meta-World Reach have their own Table 1 sweeps (every method, one file each).
#   lpdt sweep  -c configs/sweeps/table1_cpu.yaml --list runs_dir=results    # done / left, estimated cost
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/table1_cpu.yaml sweep.executor=serial "sweep.only=family=point_robot"
#   lpdt report --sweep configs/sweeps/table1_cpu.yaml runs_dir=results --table 1   # the committed cells
name: table1-cpu
include:
  - point_robot_cpu_table1.yaml                                   # Prompt-DT, Prompt-Rein, Meta-DT, LPDT x 2
  - point_robot_cpu_context.yaml                                  # CORRO, CSRO
  - {sweep: cheetah_cpu_r2.yaml, only: "train.ratio=1.0"}          # Prompt-DT, LPDT x 2, Meta-DT
  - cheetah_cpu_rein.yaml                                         # Prompt-Rein
  - {sweep: cheetah_dir_cpu_context.yaml, only: "train.ratio=1.0"} # CORRO, CSRO
  - {sweep: cheetah_vel_cpu_context.yaml, only: "train.ratio=1.0"}
  - ant_dir_cpu_table1.yaml                                       # all seven
  - reach_cpu_table1.yaml                                         # all seven
sweep: {executor: process, workers: 2}
