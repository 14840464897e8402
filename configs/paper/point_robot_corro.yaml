# CORRO (Yuan & Lu, ICML 2022), a context-based baseline of the paper's Table 1, on point_robot at PKU-RL/CORRO's
# scale (its Point-robot config (SAC 64 x 64); 210ad40: CVAE, contrastive encoder 200k steps, SAC 200k updates). Needs a GPU or a long
# CPU run. Its data are the family's paper data (the same collect settings as configs/paper/point_robot.yaml):
#   lpdt collect -c configs/paper/point_robot_corro.yaml
#   lpdt train   -c configs/paper/point_robot_corro.yaml --eval
# What differs from CORRO's code is in docs/fidelity.md ("CORRO").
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
  variant: corro
  reg: none
  corro:
    z_dim: 5
    encoder_hidden: [64, 64]
    negatives: generative
    negatives_n: 16
    temperature: 0.1
    cvae_hidden: 64
    cvae_latent: 5
    cvae_beta: 0.2
    cvae_steps: 150000     # the reference loads its CVAE after 5 of 100 epochs at batch 128
    encoder_steps: 180000  # the reference trains 200k steps and loads the checkpoint at 180k
    encoder_batch_size: 64
    hidden: [64, 64]
    lr: 3.0e-4
    gamma: 0.99
    tau: 0.005
    alpha: 0.2
    meta_batch: 16
    batch_size: 256
train:
  quality: expert
  steps: 200000            # 1000 iterations x 200 updates
  log_every: 1000
  ckpt_every: 10000
eval:
  episodes: 20
  seeds: [0, 1, 2]
