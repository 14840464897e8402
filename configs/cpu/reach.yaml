# Smoke-scale end-to-end run of the whole pipeline (collect -> train -> eval) on reach, sized to
# finish in a few minutes on a laptop CPU: tiny SAC budgets, so the data (and the scores) are far from
# the paper's. It checks that everything runs; the paper-scale version is configs/paper/reach.yaml.
#   lpdt collect -c configs/cpu/reach.yaml
#   lpdt train   -c configs/cpu/reach.yaml --eval
# Add more qualities later with collect.qualities=[medium,expert,mixed]: finished SAC checkpoints are
# reused, only the missing datasets are rolled out.
family: reach
data_dir: data/cpu           # apart from paper-scale data (data/) and runs (runs/)
runs_dir: runs/cpu
collect:
  backend: ensemble        # all 20 tasks' SAC in one batched network (fast path)
                           # every task: training uses all 15 train tasks (0-14), eval the 5 test tasks (15-19)
  sac_steps: 400           # full scale: the family default, 1M per task (sac_steps: null)
  learning_starts: 100
  checkpoint_every: 200
  checkpoint_eval_episodes: 2
  episodes: 4
  prompt_episodes: 2
  qualities: [expert]
model:
  reg: none
  backbone: {kind: scratch, n_layer: 3, n_head: 1, hidden: 128}
train:
  quality: expert
  steps: 50                # paper: ~50k
  warmup_steps: 10         # paper: 10k
  lr: 1.0e-3               # paper: 1e-4
  batch_per_task: 1        # paper: 8
  log_every: 10
  ckpt_every: 50
eval:
  episodes: 2              # paper: 20
  seeds: [0]               # paper: [0, 1, 2]
