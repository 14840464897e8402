# CSRO (Gao et al., NeurIPS 2023), a context-based baseline of the paper's Table 1, on Point-robot, sized for a
# laptop CPU, with MoreanP/CSRO's Point-robot values (configs/point-robot.json: plain SAC without BRAC's
# penalty, reward scale 100, discount 0.9, CLUB weight 25, context batch 1024). The data are Point-robot's usual ones.
#   lpdt collect -c configs/cpu/point_robot.yaml
#   lpdt train   -c configs/cpu/point_robot_csro.yaml --eval
family: point_robot
collect:
  backend: ensemble        # = configs/cpu/point_robot.yaml
  sac_steps: 2000
  checkpoint_every: 200
  episodes: 100
  prompt_episodes: 5
model:
  variant: csro
  reg: none
  csro:
    z_dim: 20
    club_weight: 25
    focal_weight: 10
    brac: false            # the reference's use_brac 0 on Point-robot
    reward_scale: 100
    gamma: 0.9
    hidden: [256, 256, 256]
    meta_batch: 16
    batch_size: 256
    context_batch: 1024
train:
  quality: expert
  steps: 300               # the reference: 65k; 0.57 updates/s on one loaded CPU thread (~9 min)
  log_every: 100
  ckpt_every: 500
eval:
  episodes: 20
  seeds: [0, 1, 2]
