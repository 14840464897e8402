# Meta-World Reach (ml1/reach-v3; the paper's Reach-v2 is v3 in metaworld 3.x) at the Cheetah study's CPU
# budget, for Table 1 (configs/sweeps/table1_cpu.yaml): expert data from configs/cpu/reach_data.yaml
# (goal-conditioned multitask SAC, success 1.00 on every goal, docs/results.md), ratio 1.0, 2,000 steps
# (warm-up 200, lr 1e-3), batch 1 x 15 training goals, 20 episodes x 3 eval seeds on the 5 test goals,
# 3 training seeds; LPDT = SmolLM2-135M's first 2 layers, LoRA r 64 (round two's path); Meta-DT with a
# 2,000-step world model, the first 20 % of its steps without a prompt, at each test goal's best offline return.
# CORRO and CSRO: neither reference has a Meta-World config, so both run at their Cheetah-vel values (the
# defaults of model.corro / model.csro) and Cheetah-vel's step counts (CORRO 2,000 updates + 2,000 CVAE + 2,000
# encoder steps; CSRO 500), measured on these data at one torch thread beside a training cell
# (benchmarks/context_rl_speed.py: CORRO 5.45 updates/s, ~390 s a cell; CSRO 0.97, ~510 s; docs/results.md).
#   lpdt sweep -c configs/sweeps/reach_cpu_table1.yaml --list runs_dir=results
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/reach_cpu_table1.yaml sweep.executor=serial "sweep.only=method=prompt-dt"
name: reach-cpu-table1
base: ../cpu/reach_data.yaml
collect: true
overrides:
  - train.quality=expert
  - train.steps=2000
  - train.warmup_steps=200
  - train.lr=1.0e-3
  - train.batch_per_task=1          # 15 sequences per step
  - train.log_every=50
  - train.ckpt_every=500
  - train.eval_every=500
  - eval.curve_episodes=5
  - eval.episodes=20
  - eval.seeds=[0,1,2]
  - model.metadt.wm_steps=2000
  - model.metadt.no_prompt_steps=400
# actions=env: the env's own action units, as these cells ran (before model.<method>.actions; on a [-1, 1] box
# the same as the default unit)
methods:
  lpdt-classifier: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                    model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
                    model.backbone.lora_alpha=128, model.reg=classifier]
  lpdt-infonce: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                 model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
                 model.backbone.lora_alpha=128, model.reg=infonce]
  corro: [model.backbone.kind=scratch, model.variant=corro, model.reg=none, model.corro.actions=env, train.steps=2000,
          model.corro.cvae_steps=2000, model.corro.encoder_steps=2000]
  csro: [model.backbone.kind=scratch, model.variant=csro, model.reg=none, model.csro.actions=env, train.steps=500]
  # LPDT-Rein-Classifier and LPDT-Rein-InfoNCE (the paper's Table 1 rows)
  lpdt-rein: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
              model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
              model.backbone.lora_alpha=128, model.variant=reinformer, model.reg=classifier]
  lpdt-rein-infonce: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                      model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
                      model.backbone.lora_alpha=128, model.variant=reinformer, model.reg=infonce]
grid:
  family: [reach]
  train.seed: [0, 1, 2]
  method: [prompt-dt, prompt-rein, corro, csro, meta-dt, lpdt-classifier, lpdt-infonce, lpdt-rein, lpdt-rein-infonce]
sweep: {executor: process, workers: 2}
