# Issue 10's optional arm: LPDT with InfoNCE prompt regularisation on Cheetah-dir, ratio 1.0, 3 training
# seeds, beside the study of configs/sweeps/cheetah_cpu.yaml. Every setting equals that study's
# `lpdt-infonce` method and Cheetah-dir cells (a test checks it), and the sweep has the same name, so its
# runs land in runs/cheetah-cpu/ and `lpdt report --runs-dir results/cheetah-cpu` shows them beside the
# other methods. Cost: ~25 min per cell on one torch thread (two at a time).
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/cheetah_cpu_infonce.yaml [sweep.only=train.seed=0]
name: cheetah-cpu
collect: true
overrides:
  - data_dir=data/cpu-study
  - train.quality=expert
  - train.steps=2000
  - train.warmup_steps=200
  - train.lr=1.0e-3
  - train.log_every=50
  - train.ckpt_every=500
  - train.eval_every=500
  - eval.curve_episodes=5
  - eval.episodes=20
  - eval.seeds=[0,1,2]
methods:
  lpdt-infonce: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                 model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
                 model.backbone.lora_alpha=128, model.reg=infonce]
family_overrides:
  cheetah_dir: [collect.backend=ensemble, "collect.tasks=[0,1]", collect.sac_steps=100000,
                collect.learning_starts=2000, collect.checkpoint_every=10000, collect.checkpoint_eval_episodes=5,
                collect.episodes=100, collect.prompt_episodes=5, "collect.qualities=[medium,expert]",
                collect.workers=2, train.batch_per_task=8, eval.target=700]
grid:
  family: [cheetah_dir]
  train.seed: [0, 1, 2]
  train.ratio: [1.0]
  method: [lpdt-infonce]
sweep: {executor: serial, workers: 1}
