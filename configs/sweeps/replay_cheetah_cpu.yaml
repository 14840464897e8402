# One Table 1 per data quality, Cheetah-dir and Cheetah-vel on SAC *replay* data (collect.replay=all: every
# training episode of each task's SAC, CORRO's saved buffer, in a seeded order; docs/fidelity.md, "replay"): the
# Cheetah study's collection settings on another folder (data/cpu-replay), Prompt-DT and LPDT-Classifier on
# Cheetah-dir at the round-two settings (cheetah_cpu_r2.yaml), CORRO and CSRO on both families at the Cheetah-vel
# reference values of cheetah_dir_cpu_context.yaml with actions in [-1, 1] (the default; the same on this box)
# and larger budgets: CORRO's encoder 20,000 steps (~2 min at ~167 steps/s; 2,000 left it at chance on most
# Cheetah-vel cells), CVAE 5,000, 10,000 SAC updates (5 % of 200k; ~17 min at 9.8 updates/s); CSRO 10,000 updates
# (10 % of 105k; Cheetah-dir ~30 min at ~5.5 updates/s, Cheetah-vel ~2.8 h at ~1 update/s). The Cheetah-dir CSRO
# cells ran 3,000 first and were trained on to 10,000 once its own update given the true task reached 300 only
# there (benchmarks/context_oracle.py --arms csro-oracle; docs/results.md). train.steps is not in a run's name: a
# longer budget continues a cell.
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/replay_cheetah_cpu.yaml --list
#   (run it through configs/sweeps/replay_cpu.yaml, which leaves out Prompt-DT and LPDT on Cheetah-vel)
extends: cheetah_cpu_r2.yaml
name: replay-cheetah-cpu
overrides:   # cheetah_cpu_r2.yaml's, on the replay data
  - data_dir=data/cpu-replay
  - collect.replay=all
  - train.quality=replay
  - train.steps=2000
  - train.warmup_steps=200
  - train.lr=1.0e-3
  - train.log_every=50
  - train.ckpt_every=500
  - train.eval_every=500
  - eval.curve_episodes=5
  - eval.episodes=20
  - eval.seeds=[0,1,2]
family_overrides:   # cheetah_cpu.yaml's collections, writing the replay quality beside the expert one (prompts)
  cheetah_dir: [collect.backend=ensemble, "collect.tasks=[0,1]", collect.sac_steps=100000,
                collect.learning_starts=2000, collect.checkpoint_every=10000, collect.checkpoint_eval_episodes=5,
                collect.episodes=100, collect.prompt_episodes=5, "collect.qualities=[expert,replay]",
                collect.workers=2, train.batch_per_task=8, eval.target=700]
  cheetah_vel: [collect.backend=multitask, collect.sac_steps=150000, collect.learning_starts=2000, collect.hidden=256,
                collect.batch_size=256, collect.checkpoint_every=15000, collect.checkpoint_eval_episodes=3,
                collect.episodes=100, collect.prompt_episodes=5, "collect.qualities=[expert,replay]",
                collect.rollout_noise=0.25, collect.workers=2, train.batch_per_task=1]
methods:
  corro: [model.backbone.kind=scratch, model.variant=corro, model.reg=none, train.steps=10000, train.eval_every=1000,
          model.corro.cvae_steps=5000, model.corro.encoder_steps=20000, model.corro.stage_log_every=500]
  csro: [model.backbone.kind=scratch, model.variant=csro, model.reg=none, train.steps=10000, train.eval_every=500]
grid:   # every method on both families; configs/sweeps/replay_cpu.yaml takes Prompt-DT and LPDT on Cheetah-dir only
  family: [cheetah_dir, cheetah_vel]
  train.seed: [0, 1, 2]
  method: [corro, csro, prompt-dt, lpdt-classifier]
sweep: {executor: process, workers: 2}
