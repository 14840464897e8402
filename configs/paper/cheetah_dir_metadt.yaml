# Meta-DT (Wang et al., NeurIPS 2024), the paper's Table 1 baseline, on cheetah_dir at Meta-DT's own settings
# (NJU-RL/Meta-DT at d568100: configs/args_half_cheetah_dir.py and train_meta_dt.py, the values its code runs).
# Needs a GPU for this budget. Its data are the family's paper data (the same collect settings):
#   lpdt collect -c configs/paper/cheetah_dir_metadt.yaml   (the same data as configs/paper/cheetah_dir.yaml)
#   lpdt train   -c configs/paper/cheetah_dir_metadt.yaml --eval
# What still differs from Meta-DT's code is in docs/fidelity.md ("Meta-DT"): its training histories run
# across episode boundaries, its z_0 is a zero vector, its test-time prompt comes from its own rollouts.
family: cheetah_dir
collect:
  backend: ensemble
  sac_steps: null          # the family's paper setting (point_robot 2,000; MuJoCo 500k)
  checkpoint_every: 10000  # 50 checkpoints of 500k steps, each scored to pick medium/expert
  # Meta-DT's SAC settings (its configs/args_half_cheetah_dir.py; docs/fidelity.md lists what still differs)
  learning_starts: 10000   # Meta-DT's start_steps: uniform random actions for the first steps
  buffer_size: 10000       # Meta-DT's replay_size (capped at sac_steps)
  hidden: 128
  lr: 3.0e-4
  batch_size: 256
  gamma: 0.99
  tau: 0.005
  ent_coef: 0.2            # fixed α
  checkpoint_eval_episodes: 5  # Meta-DT's num_eval_episodes (deterministic episodes per checkpoint)
  episodes: 100
  prompt_episodes: 5
model:
  variant: metadt
  reg: none
  context_len: 20            # dt_horizon
  prompt_len: 5              # prompt_length
  backbone: {kind: scratch, n_layer: 3, n_head: 1, hidden: 128, dropout: 0.1}   # dt_n_layer/head/embed_dim
  metadt:
    context_dim: 16          # context_dim
    context_hidden: 128      # context_hidden_dim
    horizon: 4               # context_horizon
    wm_batch_size: 128       # context_batch_size
    wm_lr: 1.0e-3            # context_lr
    wm_steps: 188113       # context_train_epochs 601 x ceil(40,000 training transitions / 128)
    state_weight: 0          # its world model for point_robot / cheetah / ant / reach decodes rewards only
    prompt: complementary
    no_prompt_steps: 20000    # warm_train: the first steps without a prompt
train:
  quality: expert
  steps: 100000             # max_step
  lr: 6.0e-6                 # dt_lr
  weight_decay: 1.0e-4       # dt_weight_decay
  warmup_steps: 10000        # meta_dt_warmup_steps
  grad_clip: 0.25
  batch_per_task: 64          # meta_dt_batch_size 128 over all training tasks' segments: 64 x 2 tasks = 128
  amp: auto
  ckpt_every: 10000
eval:
  target: dataset_max        # each test task's best offline return (its task_info 'return_scale'[1])
  episodes: 20
  seeds: [0, 1, 2]
