# CORRO (Yuan & Lu, ICML 2022), a context-based baseline of the paper's Table 1, on Cheetah-dir at CPU scale,
# on the Cheetah study's data (configs/cpu/cheetah_dir_data.yaml: the collect keys below are that preset's).
# PKU-RL/CORRO ships no Cheetah-dir config: its Cheetah-vel values are used (docs/fidelity.md, "CORRO").
# A run: the CVAE stage, the contrastive encoder stage, then SAC on cat(state, task vector).
#   lpdt collect -c configs/cpu/cheetah_dir_data.yaml
#   lpdt train   -c configs/cpu/cheetah_dir_corro.yaml --eval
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
    meta_batch: 16         # capped at the family's 2 training tasks
    batch_size: 256
train:
  quality: expert
  steps: 3000              # the reference: 200k SAC updates (1.5 %); sized so a cell costs what a Prompt-DT cell does
  log_every: 50
  ckpt_every: 500
  eval_every: 500
eval:
  target: 700              # unused (no return conditioning); kept equal to the study's for its records
  curve_episodes: 5
  episodes: 20
  seeds: [0, 1, 2]
