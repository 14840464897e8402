# Fidelity round two, "after": the Cheetah study's Prompt-DT, LPDT-Classifier and LPDT-InfoNCE
# cells (both families, ratios 1.0 and 0.1, 3 training seeds) on the reference path, beside the committed
# "before" cells of configs/sweeps/cheetah_cpu.yaml. Same data, budgets, seeds and evaluation as that
# study (it extends it); what differs is only what round two changed, each the method's reference code's:
# - LPDT-InfoNCE: tau 0.1, one query/key pair per task (model.infonce_temperature, model.infonce_pairs);
# - LPDT-*: the prompt window's own return-to-go, a random window (model.prompt_rtg=window, LPDT's code);
# - Prompt-DT: the episode's return-to-go, the window before the episode's last step (mxu34/prompt-dt);
# - the regulariser's head: Linear(E, E) -> ReLU -> Linear(E, out), E = 576 on SmolLM2 (model.reg_arch);
# - Meta-DT: evaluated at each test task's best offline return (eval.target=dataset_max, Meta-DT's code).
#   Its "before" checkpoints are not committed, so its cells here are trained again (on this machine's
#   data), and benchmarks/cheetah_study.sh also evaluates each at the study's fixed target (eval label
#   target700 on Cheetah-dir, target0 on Cheetah-vel): the target's effect on one and the same model.
# Its own runs folder (runs/cheetah-cpu-r2; small files exported to results/cheetah-cpu-r2/), so
# `lpdt report --runs-dir results/cheetah-cpu` and `... results/cheetah-cpu-r2` are before and after.
# Cost per cell, one torch thread, two cells at a time: Cheetah-dir LPDT ~17 min of training plus ~4 min
# of evaluation, Prompt-DT less; Cheetah-vel ~50 + ~10 min.
#   SWEEP=configs/sweeps/cheetah_cpu_r2.yaml benchmarks/cheetah_study.sh
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/cheetah_cpu_r2.yaml "sweep.only=family=cheetah_dir,train.seed=0"
extends: cheetah_cpu.yaml
name: cheetah-cpu-r2
overrides:   # cheetah_cpu.yaml's, without its pins of the pre-round-two behaviour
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
methods:   # cheetah_cpu.yaml's Meta-DT (world model 2,000 steps, first 20 % without a prompt), at Meta-DT's target
  meta-dt: [model.backbone.kind=scratch, model.variant=metadt, model.reg=none, model.metadt.prompt=complementary,
            model.metadt.wm_steps=2000, model.metadt.no_prompt_steps=400, eval.target=dataset_max]
grid:
  family: [cheetah_dir, cheetah_vel]
  train.seed: [0, 1, 2]
  train.ratio: [1.0, 0.1]
  method: [prompt-dt, lpdt-classifier, lpdt-infonce, meta-dt]
# two cells at a time, one torch thread each (the process pool gives each worker cores // workers)
sweep: {executor: process, workers: 2}
