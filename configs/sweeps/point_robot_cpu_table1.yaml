# Point-robot at the Cheetah study's CPU budget, for Table 1 (configs/sweeps/table1_cpu.yaml): expert data,
# ratio 1.0, 2,000 steps (warm-up 200, lr 1e-3), 20 episodes x 3 eval seeds on the 5 test tasks, 3 training
# seeds; LPDT = SmolLM2-135M's first 2 layers, LoRA r 64, as in configs/sweeps/cheetah_cpu_r2.yaml (the
# reference path of fidelity round two); Meta-DT with a 2,000-step world model, the first 20 % of its steps
# without a prompt, evaluated at each test task's best offline return. The data are the Point-robot study's
# (configs/cpu/point_robot.yaml: 2,000 SAC steps per task, data/cpu). CORRO and CSRO come with their own
# budgets from configs/sweeps/point_robot_cpu_context.yaml (their updates are not a DT's steps).
#   lpdt sweep -c configs/sweeps/point_robot_cpu_table1.yaml --list runs_dir=results   # what is left, its cost
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/point_robot_cpu_table1.yaml sweep.executor=serial
name: point-robot-cpu-table1
base: ../cpu/point_robot.yaml
collect: true
overrides:
  - data_dir=data/cpu
  - train.quality=expert
  - train.steps=2000
  - train.warmup_steps=200
  - train.lr=1.0e-3
  - train.batch_per_task=1          # 45 sequences per step
  - train.log_every=50
  - train.ckpt_every=500
  - train.eval_every=500
  - eval.curve_episodes=5
  - eval.episodes=20
  - eval.seeds=[0,1,2]
  - model.metadt.wm_steps=2000
  - model.metadt.no_prompt_steps=400
methods:
  lpdt-classifier: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                    model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
                    model.backbone.lora_alpha=128, model.reg=classifier]
  lpdt-infonce: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                 model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
                 model.backbone.lora_alpha=128, model.reg=infonce]
  # LPDT-Rein-Classifier and LPDT-Rein-InfoNCE (the paper's Table 1 rows)
  lpdt-rein: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
              model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
              model.backbone.lora_alpha=128, model.variant=reinformer, model.reg=classifier]
  lpdt-rein-infonce: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                      model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
                      model.backbone.lora_alpha=128, model.variant=reinformer, model.reg=infonce]
grid:
  family: [point_robot]
  train.seed: [0, 1, 2]
  method: [prompt-dt, prompt-rein, meta-dt, lpdt-classifier, lpdt-infonce, lpdt-rein, lpdt-rein-infonce]
sweep: {executor: process, workers: 2}
