# CORRO (Yuan & Lu, ICML 2022), a context-based baseline of the paper's Table 1, on Cheetah-vel at CPU scale, on the
# Cheetah study's data (configs/cpu/cheetah_vel_data.yaml: the collect keys below are that preset's).
# PKU-RL/CORRO's Cheetah-vel values. The step count is sized by measurement on these data to about a Prompt-DT
# cell's cost (benchmarks/context_rl_speed.py -c configs/cpu/cheetah_vel_corro.yaml; docs/results.md).
#   lpdt collect -c configs/cpu/cheetah_vel_data.yaml
#   lpdt train   -c configs/cpu/cheetah_vel_corro.yaml --eval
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
  variant: corro
  reg: none
  corro:
    z_dim: 5
    encoder_hidden: [64, 64]
    negatives: generative
    negatives_n: 16
    temperature: 0.1
    cvae_hidden: 64        # the reference's Cheetah size
    cvae_latent: 5
    cvae_steps: 2000       # the reference: 100 epochs (it loads epoch 5: ~150k steps of batch 128 on its data)
    encoder_steps: 2000    # the reference: 200k (its checkpoint at 180k is the one used)
    hidden: [256, 256]
    meta_batch: 16         # of the 45 training tasks
    batch_size: 256
train:
  quality: expert
  steps: 2000              # the reference: 200k (1 %); measured: 4.85 updates/s, ~440 s a cell with its stages
  log_every: 50
  ckpt_every: 500
  eval_every: 500
eval:
  curve_episodes: 5
  episodes: 20
  seeds: [0, 1, 2]
