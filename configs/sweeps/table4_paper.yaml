# Table 4 at the paper's scale: Prompt-DT-Text-Embedding and Prompt-DT-Rein-Text-Embedding (a frozen
# GPT-2 embeds the prompt for a fresh DT / Reinformer) beside Prompt-DT, Prompt-Rein and LPDT (a GPU).
#   lpdt sweep -c configs/sweeps/table4_paper.yaml
name: table4-paper
collect: true
overrides: [collect.checkpoint_every=10000, collect.checkpoint_eval_episodes=5]
methods:
  text-embedding: [model.backbone.kind=scratch, model.prompt_embed=text, model.text_lm=gpt2, model.reg=none]
  text-embedding-rein: [model.backbone.kind=scratch, model.variant=reinformer, model.prompt_embed=text,
                        model.text_lm=gpt2, model.reg=none]
  lpdt-classifier: [model.backbone.kind=pretrained, model.backbone.lm=gpt2, model.backbone.finetune=lora, model.reg=classifier]
family_overrides:
  cheetah_vel: [collect.learning_starts=2000]
  cheetah_dir: [collect.learning_starts=10000]
  ant_dir: [collect.learning_starts=2000]
base: ../paper/cheetah_vel.yaml
grid:
  method: [prompt-dt, text-embedding, prompt-rein, text-embedding-rein, lpdt-classifier]
  family: [cheetah_vel, cheetah_dir, ant_dir]
  train.seed: [0, 1, 2]
sweep: {executor: process, workers: 1}
