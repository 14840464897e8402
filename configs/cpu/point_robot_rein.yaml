# Prompt-Rein (Reinformer tokens s, R, a; expectile return head m 0.99, η 1; the action conditioned on
# the model's own predicted return) on Point-robot with a scratch GPT-2, sized for a laptop CPU.
# Paper-scale: configs/paper/ant_dir_rein.yaml. LPDT-Rein here: model.backbone.kind=pretrained
# model.backbone.lm=smollm2-135m model.backbone.n_layers_keep=2 (offline).
#   lpdt collect -c configs/cpu/point_robot.yaml
#   lpdt train   -c configs/cpu/point_robot_rein.yaml --eval
#   lpdt eval    RUN eval.rein_inference=target      # the same run with DT-style fixed targets
family: point_robot
collect:
  backend: ensemble        # all 50 tasks' SAC in one batched network (fast path)
  sac_steps: 2000          # the paper's setting for point_robot
  checkpoint_every: 200
  episodes: 100
  prompt_episodes: 5
model:
  variant: reinformer
  expectile: 0.99
  return_weight: 1.0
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
  rein_inference: predicted
