# Meta-DT (Wang et al., NeurIPS 2024; the paper's strongest Table 1 baseline) on Point-robot, sized
# for a laptop CPU: `lpdt train` first pre-trains the world model (context encoder + reward/next-state
# decoder) on the training tasks' transitions, freezes it, then trains the decision transformer whose
# state tokens carry the task representation z_t, with the complementary prompt (the demonstration
# window where the world model errs most). Meta-DT's point_robot settings where they fit a CPU.
#   lpdt collect -c configs/cpu/point_robot.yaml
#   lpdt train   -c configs/cpu/point_robot_metadt.yaml --eval
# Zero-shot (no prompt in training or at test time): model.metadt.prompt=none.
# LPDT + Meta-DT's context: model.backbone.kind=pretrained model.backbone.lm=smollm2-135m
#   model.backbone.n_layers_keep=2 (offline).
family: point_robot
collect:
  backend: ensemble        # all 50 tasks' SAC in one batched network (fast path)
  sac_steps: 2000          # the paper's setting for point_robot
  checkpoint_every: 200
  episodes: 100
  prompt_episodes: 5
model:
  variant: metadt
  reg: none
  backbone: {kind: scratch, n_layer: 3, n_head: 1, hidden: 128}
  metadt:
    context_dim: 16        # Meta-DT's point_robot settings
    context_hidden: 128
    horizon: 4
    wm_steps: 1000         # Meta-DT: 301 epochs over every transition at batch 128
    wm_batch_size: 128
    wm_lr: 1.0e-3
    prompt: complementary
    select: max
    no_prompt_steps: 200   # Meta-DT: the first 20k of 100k steps without a prompt (20 %)
train:
  quality: expert
  steps: 1000              # Meta-DT: 100k
  warmup_steps: 100        # Meta-DT: 10k
  lr: 1.0e-3               # Meta-DT: 1e-4 (with 100x more steps)
  batch_per_task: 2        # Meta-DT: batch 128 over all tasks' segments
eval:
  target: dataset_max      # Meta-DT's: each test task's best offline return
  episodes: 20
  seeds: [0, 1, 2]
