# Table 4 at CPU scale: the Text-Embedding ablation. A frozen SmolLM2 (first 2 layers) embeds the
# prompt for a freshly initialised Prompt-DT / Prompt-Rein, beside plain Prompt-DT / Prompt-Rein
# and LPDT, 3 training seeds: does the LM help as a prompt encoder, or as the policy's initialisation?
#   lpdt sweep -c configs/sweeps/table4_cpu.yaml
name: table4-cpu
collect: true
overrides: [data_dir=data/cpu, train.steps=2000, train.warmup_steps=200, train.lr=1.0e-3, train.batch_per_task=2,
            eval.episodes=20, "eval.seeds=[0,1,2]"]
methods:
  text-embedding: [model.backbone.kind=scratch, model.prompt_embed=text, model.text_lm=smollm2-135m,
                   model.text_lm_layers=2, model.reg=none]
  text-embedding-rein: [model.backbone.kind=scratch, model.variant=reinformer, model.prompt_embed=text,
                        model.text_lm=smollm2-135m, model.text_lm_layers=2, model.reg=none]
  lpdt-classifier: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                    model.backbone.finetune=lora, model.reg=classifier]
family_overrides:
  cheetah_dir: [data_dir=data/cpu-100k, collect.sac_steps=100000, collect.checkpoint_every=10000, collect.learning_starts=2000, eval.target=700]
base: ../cpu/point_robot.yaml
grid:
  method: [prompt-dt, text-embedding, prompt-rein, text-embedding-rein, lpdt-classifier]
  family: [point_robot, cheetah_dir]
  train.seed: [0, 1, 2]
sweep: {executor: process, workers: 1}
