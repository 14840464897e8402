# Prompt-DT (scratch GPT-2: 3 layers, 1 head, 128 wide) on Point-robot, sized for a laptop CPU.
# The paper-scale version is configs/paper/point_robot.yaml.
#   lpdt collect -c configs/cpu/point_robot.yaml
#   lpdt train   -c configs/cpu/point_robot.yaml --eval
family: point_robot
collect:
  backend: ensemble        # all 50 tasks' SAC in one batched network (fast path)
  sac_steps: 2000          # the paper's setting for point_robot
  checkpoint_every: 200
  episodes: 100
  prompt_episodes: 5
model:
  reg: none
  backbone: {kind: scratch, n_layer: 3, n_head: 1, hidden: 128}
train:
  quality: expert
  steps: 1000              # paper: ~50k (about 4 min on 2 CPU cores at this batch)
  warmup_steps: 100        # paper: 10k
  lr: 1.0e-3               # paper: 1e-4 (with 50x more steps)
  batch_per_task: 2        # paper: 8
eval:
  episodes: 20
  seeds: [0, 1, 2]
