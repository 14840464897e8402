# Prompt-DT-Text-Embedding (paper §4.4, Table 4) on ant_dir: a FROZEN pre-trained GPT-2 encodes the
# prompt tokens; its hidden states, projected to width 128, replace the prompt embeddings of a
# freshly initialised Prompt-DT whose scratch GPT-2 (3 layers, 1 head, 128 wide) trains as usual.
# It asks whether LPDT's gain is only better prompt representations (it is not, per Table 4).
#   Prompt-DT-Rein-Text-Embedding:  model.variant=reinformer
#   other families:                 family=cheetah_dir | cheetah_vel
# Needs a GPU and the hub (or a local GPT-2 folder: model.text_lm=/path/to/gpt2).
family: ant_dir
collect:
  backend: ensemble
  sac_steps: null          # the family's paper setting (point_robot 2,000; MuJoCo 500k)
  checkpoint_every: 10000  # 50 checkpoints of 500k steps, each scored to pick medium/expert
  # Meta-DT's SAC settings (its configs/args_ant_dir.py; docs/fidelity.md lists what still differs)
  learning_starts: 2000    # Meta-DT's start_steps: uniform random actions for the first steps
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
  variant: dt
  context_len: 20          # K
  prompt_len: 5            # K*
  reg: none                # Table 4's Text-Embedding column is the vanilla (unregularised) Prompt-DT
  prompt_embed: text
  text_lm: gpt2            # frozen; never stored in checkpoints
  text_lm_layers: null     # all 12 layers
  backbone:
    kind: scratch
    n_layer: 3
    n_head: 1
    hidden: 128
    dropout: 0.1
train:
  quality: expert
  steps: 50000
  batch_per_task: 8
  lr: 1.0e-4
  weight_decay: 1.0e-4
  warmup_steps: 10000
  grad_clip: 0.25
  amp: auto                # bf16 autocast on CUDA
  ckpt_every: 5000
eval:
  episodes: 20
  seeds: [0, 1, 2]
