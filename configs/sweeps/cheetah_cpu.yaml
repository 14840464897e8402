# The Cheetah study at CPU scale: Cheetah-dir and Cheetah-vel; Prompt-DT vs LPDT-Classifier (SmolLM2-135M,
# first 2 layers, LoRA) vs the same architecture from random weights, fully fine-tuned (the pre-training
# control) vs Meta-DT (few-shot, scratch backbone); data ratios 1.0 and 0.1; 3 training seeds; 20 eval episodes x 3 eval seeds on the test tasks;
# learning curves every 500 steps. Data: configs/cpu/cheetah_{dir,vel}_data.yaml (collected first when
# missing; the collect.* keys below must equal those presets', a test checks it).
# Cost (2 cores, one torch thread per cell, two cells at a time), measured from the committed files:
# Cheetah-vel ~14 CPU-hours, Cheetah-dir ~9 (some cells on a loaded machine), data collection apart
# (docs/results.md), so it runs over several sessions: re-running skips finished cells, and
#   benchmarks/cheetah_study.sh            # sweep, extra Cheetah-dir eval at target 1500, export, report
# commits nothing itself; results/cheetah-cpu/ holds the small files of every finished cell.
# Cells are ordered family, seed, ratio, method, so a partial study is balanced across methods.
#   lpdt sweep -c configs/sweeps/cheetah_cpu.yaml [sweep.only=family=cheetah_dir]
#   lpdt report --runs-dir results/cheetah-cpu --table all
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
  # what lpdt did before fidelity round two, pinned so the committed cells stay this study ("before");
  # configs/sweeps/cheetah_cpu_r2.yaml runs the same cells on the reference path ("after")
  - model.reg_hidden=128
  - model.reg_arch=deep
  - model.infonce_temperature=1.0
  - model.infonce_pairs=all
  - model.prompt_rtg=episode
  - model.prompt_window=random
methods:
  lpdt-classifier: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                    model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
                    model.backbone.lora_alpha=128, model.reg=classifier]
  random-init: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                model.backbone.init=random, model.backbone.finetune=full, model.reg=classifier]
  # LPDT with InfoNCE: not in this grid; configs/sweeps/cheetah_cpu_infonce.yaml runs it on every LPDT cell
  lpdt-infonce: [model.backbone.kind=pretrained, model.backbone.lm=smollm2-135m, model.backbone.n_layers_keep=2,
                 model.backbone.init=pretrained, model.backbone.finetune=lora, model.backbone.lora_r=64,
                 model.backbone.lora_alpha=128, model.reg=infonce]
  # Meta-DT: world model 2000 steps, then the policy; the first 20 % of steps without a prompt
  meta-dt: [model.backbone.kind=scratch, model.variant=metadt, model.reg=none, model.metadt.prompt=complementary,
            model.metadt.wm_steps=2000, model.metadt.no_prompt_steps=400]
family_overrides:
  # = configs/cpu/cheetah_dir_data.yaml; eval target 700 fits the data (both targets are reported)
  cheetah_dir: [collect.backend=ensemble, "collect.tasks=[0,1]", collect.sac_steps=100000,
                collect.learning_starts=2000, collect.checkpoint_every=10000, collect.checkpoint_eval_episodes=5,
                collect.episodes=100, collect.prompt_episodes=5, "collect.qualities=[medium,expert]",
                collect.workers=2, train.batch_per_task=8, eval.target=700]
  # = configs/cpu/cheetah_vel_data.yaml; one sequence per task and step (45 per batch)
  cheetah_vel: [collect.backend=multitask, collect.sac_steps=150000, collect.learning_starts=2000, collect.hidden=256,
                collect.batch_size=256, collect.checkpoint_every=15000, collect.checkpoint_eval_episodes=3,
                collect.episodes=100, collect.prompt_episodes=5, "collect.qualities=[medium,expert]",
                collect.rollout_noise=0.25, collect.workers=2, train.batch_per_task=1]
grid:
  family: [cheetah_dir, cheetah_vel]
  train.seed: [0, 1, 2]
  train.ratio: [1.0, 0.1]
  method: [prompt-dt, lpdt-classifier, random-init, meta-dt]
sweep: {executor: serial, workers: 1}
