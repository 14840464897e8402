# Table 2 at CPU scale: the prompt regulariser. LPDT (SmolLM2, first 2 layers, LoRA) with no
# regulariser, the classifier and InfoNCE, beside Prompt-DT, 3 training seeds.
#   lpdt sweep -c configs/sweeps/table2_cpu.yaml
#   lpdt report --runs-dir runs/table2-cpu --table 1
name: table2-cpu
collect: true
overrides: [data_dir=data/cpu, train.steps=2000, train.warmup_steps=200, train.lr=1.0e-3, train.batch_per_task=2,
            eval.episodes=20, "eval.seeds=[0,1,2]"]
methods:
  lpdt: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2, model.backbone.finetune=lora, model.reg=none]
  lpdt-classifier: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2, model.backbone.finetune=lora, model.reg=classifier]
  lpdt-infonce: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2, model.backbone.finetune=lora, model.reg=infonce]
family_overrides:
  cheetah_dir: [data_dir=data/cpu-100k, collect.sac_steps=100000, collect.checkpoint_every=10000, collect.learning_starts=2000, eval.target=700]
base: ../cpu/point_robot.yaml
grid:
  method: [prompt-dt, lpdt, lpdt-classifier, lpdt-infonce]
  family: [point_robot, cheetah_dir]
  train.seed: [0, 1, 2]
sweep: {executor: process, workers: 1}
