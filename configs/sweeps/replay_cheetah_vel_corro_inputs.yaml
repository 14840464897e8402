# CORRO on Cheetah-vel's replay data with its encoder's inputs standardised (model.corro.inputs=standardised, an
# option off by default) and reward-randomisation negatives (model.corro.negatives=reward): the pairing that
# benchmarks/corro_negatives.py measured on the replay sweep's CORRO cell (docs/results.md): on raw inputs its
# encoder stays at chance whatever its negatives, the true other-task rewards included; standardised, the CVAE's
# negatives are told apart by their decoded s' instead of by task, and reward noise is the reference's other
# negative. Otherwise the replay sweep's CORRO cell (encoder 20,000 steps, 10,000 SAC updates, its evaluation),
# in the same study folder.
#   OMP_NUM_THREADS=1 lpdt sweep -c configs/sweeps/replay_cheetah_vel_corro_inputs.yaml sweep.executor=serial
extends: replay_cheetah_cpu.yaml
name: replay-cheetah-cpu
methods:
  corro-inputs-std: [model.backbone.kind=scratch, model.variant=corro, model.reg=none, train.steps=10000,
                     train.eval_every=1000, model.corro.encoder_steps=20000, model.corro.stage_log_every=500,
                     model.corro.inputs=standardised, model.corro.negatives=reward]
grid:
  family: [cheetah_vel]
  train.seed: [0, 1, 2]
  method: [corro-inputs-std]
