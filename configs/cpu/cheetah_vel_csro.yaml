# CSRO (Gao et al., NeurIPS 2023), a context-based baseline of the paper's Table 1, on Cheetah-vel at CPU scale, on the
# Cheetah study's data (configs/cpu/cheetah_vel_data.yaml: the collect keys below are that preset's).
# MoreanP/CSRO's cheetah-vel.json values. The step count is sized by measurement on these data to about a Prompt-DT
# cell's cost (benchmarks/context_rl_speed.py -c configs/cpu/cheetah_vel_csro.yaml; docs/results.md).
#   lpdt collect -c configs/cpu/cheetah_vel_data.yaml
#   lpdt train   -c configs/cpu/cheetah_vel_csro.yaml --eval
family: cheetah_vel
data_dir: data/cpu-study
collect:
  backend: multitask
  sac_steps: 150000         # rounds of all 50 tasks (= env steps per task)
  learning_starts: 2000
  hidden: 256
  batch_size: 256           # one minibatch drawn across all tasks
  checkpoint_every: 15000
  checkpoint_eval_episodes: 3
  episodes: 100             # per task and quality
  prompt_episodes: 5
  rollout_noise: 0.25       # data rollouts at a quarter of the policy's std: a deliberate difference from
                            # Meta-DT (full std), since at fixed alpha 0.2 the noise alone costs 0.12-0.16 m/s
                            # of tracking (docs/results.md, docs/fidelity.md)
  qualities: [medium, expert]
  workers: 2                # one job (one network); its updates use 2 torch threads
model:
  variant: csro
  reg: none
  csro:
    z_dim: 20
    club_weight: 10        # the reference's cheetah-vel.json
    focal_weight: 10
    brac: true
    penalty_init: 50
    penalty_max: 2000
    reward_scale: 5
    gamma: 0.99
    hidden: [256, 256, 256]
    meta_batch: 16         # of the 45 training tasks
    batch_size: 256
    context_batch: 100
train:
  quality: expert
  steps: 500               # the reference: 105k (0.5 %); measured: 1.05 updates/s, ~480 s a cell
  log_every: 50
  ckpt_every: 500
  eval_every: 500
eval:
  curve_episodes: 5
  episodes: 20
  seeds: [0, 1, 2]
