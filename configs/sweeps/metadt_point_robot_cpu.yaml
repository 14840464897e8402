# Meta-DT beside Prompt-DT and LPDT on Point-robot at CPU scale (the paper's Table 1 row), 3 training
# seeds. Same data, budget, batch and evaluation for every method; Meta-DT adds its world-model stage
# (model.metadt.*, applied to Meta-DT cells only: other methods ignore it and keep their run names).
# LPDT is SmolLM2-135M (offline) truncated to its first 2 layers, LoRA, classifier (as table1_cpu).
# 500 steps of batch 45 per method (the paper: ~50k-100k): measured 47 min for all 12 cells with one
# torch thread beside another job (LPDT ~9 min a cell, the others 1.5-2.5 min; docs/results.md);
# cells resume across sessions. Results: results/metadt-point-robot-cpu/ (report.md).
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/metadt_point_robot_cpu.yaml
#   lpdt report --runs-dir runs/cpu/metadt-point-robot-cpu --table all
name: metadt-point-robot-cpu
base: ../cpu/point_robot.yaml
collect: true
overrides:
  - runs_dir=runs/cpu
  - data_dir=data/cpu
  - train.steps=500
  - train.warmup_steps=50
  - train.lr=1.0e-3
  - train.batch_per_task=1                # 45 sequences per step
  - train.eval_every=250
  - eval.episodes=20
  - eval.seeds=[0,1,2]
  - model.metadt.wm_steps=1000
  - model.metadt.wm_batch_size=128
  - model.metadt.no_prompt_steps=100      # Meta-DT: the first 20 % of the steps without a prompt
  # what lpdt did before fidelity round two, pinned so the committed cells stay this study (as in
  # configs/sweeps/cheetah_cpu.yaml): the classifier's deeper head, InfoNCE's old form, the prompt's RTG
  - model.reg_hidden=128
  - model.reg_arch=deep
  - model.infonce_temperature=1.0
  - model.infonce_pairs=all
  - model.prompt_rtg=episode
  - model.prompt_window=random
methods:
  # Meta-DT as it ran here: evaluated at the family's target (its default now is eval.target=dataset_max)
  meta-dt: [model.backbone.kind=scratch, model.variant=metadt, model.reg=none, model.metadt.prompt=complementary]
  meta-dt-zero-shot: [model.backbone.kind=scratch, model.variant=metadt, model.reg=none, model.metadt.prompt=none]
  lpdt-classifier: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                    model.backbone.finetune=lora, model.reg=classifier]
grid:                      # cells in this order: seed, then method (a partial run stays balanced)
  family: [point_robot]
  train.seed: [0, 1, 2]
  method: [prompt-dt, lpdt-classifier, meta-dt, meta-dt-zero-shot]
sweep: {executor: serial, workers: 1}
