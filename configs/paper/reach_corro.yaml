# CORRO (Yuan & Lu, ICML 2022), a context-based baseline of the paper's Table 1, on Meta-World reach (v3; the paper's
# reach-v2) at the reference's scale. PKU-RL/CORRO has no Meta-World config: its Cheetah-vel values are used
# (configs/paper/cheetah_vel_corro.yaml; docs/fidelity.md, "CORRO"). Needs a GPU or a long CPU run. Its data
# are the family's paper data (the same collect settings as configs/paper/reach.yaml):
#   lpdt collect -c configs/paper/reach_corro.yaml
#   lpdt train   -c configs/paper/reach_corro.yaml --eval
family: reach
collect:
  backend: ensemble
  sac_steps: null          # the family's setting: 1M per task for Meta-World (Meta-DT's configs give none)
  checkpoint_every: 20000  # 50 checkpoints, each scored to pick medium/expert
  # Meta-DT's SAC settings (its configs/args_reach.py; docs/fidelity.md lists what still differs)
  learning_starts: 100     # Meta-DT's start_steps: uniform random actions for the first steps
  buffer_size: 10000       # Meta-DT's replay_size (capped at sac_steps)
  hidden: 128
  lr: 3.0e-5
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  ent_coef: 0.2            # fixed α
  checkpoint_eval_episodes: 5  # Meta-DT's num_eval_episodes (deterministic episodes per checkpoint)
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
    hidden: [256, 256]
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
