# CSRO (Gao et al., NeurIPS 2023), a context-based baseline of the paper's Table 1, on Meta-World reach (v3; the paper's
# reach-v2) at the reference's scale. MoreanP/CSRO has no Meta-World config: its Cheetah-vel values are used
# (configs/paper/cheetah_vel_csro.yaml; docs/fidelity.md, "CSRO"). Needs a GPU or a long CPU run. Its data
# are the family's paper data (the same collect settings as configs/paper/reach.yaml):
#   lpdt collect -c configs/paper/reach_csro.yaml
#   lpdt train   -c configs/paper/reach_csro.yaml --eval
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
  variant: csro
  reg: none
  csro:
    z_dim: 20
    encoder_hidden: [200, 200, 200]
    club_hidden: [200, 200, 200]
    club_weight: 10
    club_fit_weight: 10
    focal_weight: 10
    brac: true
    penalty_init: 50
    penalty_max: 2000
    penalty_target: 0.05
    dual_steps: 3
    dual_lr: 1.0e-4
    hidden: [256, 256, 256]
    lr: 3.0e-4
    reward_scale: 5
    gamma: 0.99
    tau: 0.005
    meta_batch: 16
    batch_size: 256
    context_batch: 100
train:
  quality: expert
  steps: 105000         # the reference's iterations x steps per iteration
  log_every: 1000
  ckpt_every: 10000
eval:
  episodes: 20
  seeds: [0, 1, 2]
