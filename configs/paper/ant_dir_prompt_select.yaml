# LPDT-Classifier-Prompt-select (paper §4.4, Table 7) on ant_dir: the LPDT run of
# configs/paper/ant_dir.yaml, evaluated with prompts chosen by online return: per test task 5
# candidate prompts (the 5 expert prompt episodes, a random 5-step window each) are each rolled out
# for 3 episodes, and the best mean return is kept. The result (runs/<name>/eval/last_select.json)
# reports the budget as online_episodes_used beside the score.
#   on an already trained LPDT run:  lpdt eval RUN eval.prompt=select eval.select_candidates=5 eval.select_episodes=3
#   LPDT-InfoNCE-Prompt-select:      model.reg=infonce;  other families: family=cheetah_dir | cheetah_vel
# Needs a GPU and the hub (or a local GPT-2 folder).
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
  context_len: 20          # K
  prompt_len: 5            # K*
  reg: classifier
  reg_weight: 0.1
  reg_hidden: null         # the regulariser head's width = the backbone's (panxulab/LPDT: 768 on GPT-2)
  infonce_temperature: 0.1 # what LPDT's code runs (info_nce's default); the paper's table says 1
  backbone:
    kind: pretrained
    lm: gpt2
    init: pretrained
    finetune: lora
    lora_r: 16
    lora_alpha: 32
    lora_dropout: 0.1
    lm_dropout: 0.1         # attention + residual dropout inside the LM (GPT-2's own 0.1; the references')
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
  prompt: select
  select_candidates: 5     # the whole expert prompt set of a task
  select_episodes: 3       # online episodes per candidate: 15 per task and seed
