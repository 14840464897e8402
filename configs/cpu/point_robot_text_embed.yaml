# Prompt-DT-Text-Embedding (paper Table 4) on Point-robot, sized for a laptop CPU: the frozen
# SmolLM2-135M (offline; its first 2 layers) encodes the prompt tokens, a fresh scratch Prompt-DT
# trains on top. Paper-scale: configs/paper/ant_dir_text_embed.yaml. Rein version: model.variant=reinformer.
#   lpdt collect -c configs/cpu/point_robot.yaml
#   lpdt train   -c configs/cpu/point_robot_text_embed.yaml --eval
family: point_robot
collect:
  backend: ensemble        # all 50 tasks' SAC in one batched network (fast path)
  sac_steps: 2000          # the paper's setting for point_robot
  checkpoint_every: 200
  episodes: 100
  prompt_episodes: 5
model:
  variant: dt
  reg: none
  prompt_embed: text
  text_lm: smollm2-135m    # frozen, never stored in checkpoints
  text_lm_layers: 2        # CPU: the first 2 of 30 layers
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
