# CPU data preset for the Cheetah study: Cheetah-dir medium + expert + prompt sets for both
# directions, sized to finish in well under 45 minutes on 2 cores (measured: docs/results.md).
# SAC: the task-batched ensemble, one SAC per direction, 100k env steps each (paper: 500k);
# checkpoints every 10k steps score the medium / expert picks.
#   lpdt collect -c configs/cpu/cheetah_dir_data.yaml
#   lpdt data info cheetah_dir data_dir=data/cpu-study
family: cheetah_dir
data_dir: data/cpu-study
collect:
  backend: ensemble
  tasks: [0, 1]             # both directions: they are the training AND the test tasks
  sac_steps: 100000         # paper: 500k per task
  learning_starts: 2000
  checkpoint_every: 10000
  checkpoint_eval_episodes: 5
  episodes: 100             # per task and quality
  prompt_episodes: 5
  qualities: [medium, expert]
  workers: 2                # one process per direction
