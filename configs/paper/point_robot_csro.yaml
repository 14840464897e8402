# CSRO (Gao et al., NeurIPS 2023), a context-based baseline of the paper's Table 1, on point_robot at MoreanP/CSRO's
# scale (its point-robot.json (plain SAC); 7db1efd). Needs a GPU or a long CPU run. Its data are the family's paper data (the same
# collect settings as configs/paper/point_robot.yaml):
#   lpdt collect -c configs/paper/point_robot_csro.yaml
#   lpdt train   -c configs/paper/point_robot_csro.yaml --eval
# What differs from CSRO's code is in docs/fidelity.md ("CSRO").
family: point_robot
collect:
  backend: ensemble
  sac_steps: null          # the family's paper setting (point_robot 2,000; MuJoCo 500k)
  checkpoint_every: 200    # 10 checkpoints of 2,000 steps
  # Meta-DT's SAC settings (its configs/args_point_robot.py; docs/fidelity.md lists what still differs)
  learning_starts: 100     # Meta-DT's start_steps: uniform random actions for the first steps
  buffer_size: 10000       # Meta-DT's replay_size (capped at sac_steps)
  hidden: 128
  lr: 3.0e-4
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  ent_coef: 0.2            # fixed α
  checkpoint_eval_episodes: 10  # Meta-DT's num_eval_episodes (deterministic episodes per checkpoint)
  episodes: 100
  prompt_episodes: 5
model:
  variant: csro
  reg: none
  csro:
    z_dim: 20
    encoder_hidden: [200, 200, 200]
    club_hidden: [200, 200, 200]
    club_weight: 25
    club_fit_weight: 10
    focal_weight: 10
    brac: false
    penalty_init: 500
    penalty_max: 2000
    penalty_target: 0.05
    dual_steps: 3
    dual_lr: 1.0e-4
    hidden: [256, 256, 256]
    lr: 3.0e-4
    reward_scale: 100
    gamma: 0.9
    tau: 0.005
    meta_batch: 16
    batch_size: 256
    context_batch: 1024
train:
  quality: expert
  steps: 65000          # the reference's iterations x steps per iteration
  log_every: 1000
  ckpt_every: 10000
eval:
  episodes: 20
  seeds: [0, 1, 2]
