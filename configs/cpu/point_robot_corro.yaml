# CORRO (Yuan & Lu, ICML 2022), a context-based baseline of the paper's Table 1, on Point-robot, sized for a
# laptop CPU, with PKU-RL/CORRO's Point-robot values (SAC 64 x 64). The data are Point-robot's usual ones.
#   lpdt collect -c configs/cpu/point_robot.yaml
#   lpdt train   -c configs/cpu/point_robot_corro.yaml --eval
# Reward-randomisation negatives instead of the CVAE's: model.corro.negatives=reward.
family: point_robot
collect:
  backend: ensemble        # = configs/cpu/point_robot.yaml
  sac_steps: 2000
  checkpoint_every: 200
  episodes: 100
  prompt_episodes: 5
model:
  variant: corro
  reg: none
  corro:
    z_dim: 5
    encoder_hidden: [64, 64]
    negatives: generative
    cvae_hidden: 64
    cvae_latent: 5
    cvae_steps: 1000       # the reference: 100 epochs (it loads epoch 5)
    encoder_steps: 1000    # the reference: 200k
    hidden: [64, 64]       # the reference's Point-robot size
    meta_batch: 16
    batch_size: 256
train:
  quality: expert
  steps: 2000              # the reference: 200k; 11.9 updates/s on one loaded CPU thread (~3 min with the stages)
  log_every: 100
  ckpt_every: 500
eval:
  episodes: 20
  seeds: [0, 1, 2]
