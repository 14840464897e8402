# CSRO (Gao et al., NeurIPS 2023), a context-based baseline of the paper's Table 1, on Cheetah-dir at CPU scale,
# on the Cheetah study's data (configs/cpu/cheetah_dir_data.yaml: the collect keys below are that preset's).
# MoreanP/CSRO ships no Cheetah-dir config: its Cheetah-vel values are used (docs/fidelity.md, "CSRO").
# A run: BRAC (SAC + a dual-KL behaviour penalty) on cat(state, task vector), the encoder trained alongside by
# the CLUB upper bound + FOCAL's distance metric.
#   lpdt collect -c configs/cpu/cheetah_dir_data.yaml
#   lpdt train   -c configs/cpu/cheetah_dir_csro.yaml --eval
family: cheetah_dir
data_dir: data/cpu-study
collect:
  backend: ensemble
  tasks: [0, 1]
  sac_steps: 100000
  learning_starts: 2000
  checkpoint_every: 10000
  checkpoint_eval_episodes: 5
  episodes: 100
  prompt_episodes: 5
  qualities: [medium, expert]
  workers: 2
model:
  variant: csro
  reg: none
  csro:
    z_dim: 20
    club_weight: 10        # the reference's Cheetah-vel values
    focal_weight: 10
    brac: true
    penalty_init: 50
    penalty_max: 2000
    reward_scale: 5
    gamma: 0.99
    hidden: [256, 256, 256]
    meta_batch: 16         # capped at the family's 2 training tasks
    batch_size: 256
    context_batch: 100
train:
  quality: expert
  steps: 1000              # the reference: 105k (1 %); sized so a cell costs about what a Prompt-DT cell does
  log_every: 50
  ckpt_every: 500
  eval_every: 500
eval:
  target: 700              # unused (no return conditioning); kept equal to the study's for its records
  curve_episodes: 5
  episodes: 20
  seeds: [0, 1, 2]
