# CPU data preset for Ant-dir (Table 1's third column): expert + prompt sets for all 50 goal directions
# (train 0-44, test 45-49, 200-step episodes), sized for 60 minutes wall on 2 cores (measured 57 min;
# docs/results.md, "Ant-dir data"). Its expert data return 557 on the test directions, short of a 600 bar;
# the checkpoints themselves score 595-670 with their mean action.
# SAC: one task-conditioned SAC over the 50 directions (collect.backend=multitask, as for Cheetah-vel and
# Reach), seeing each task in its own frame (collect.task_frame: the world turned so that the goal points
# along +x, which makes the 50 directions one task up to the ant's starting heading; the saved per-task
# actors fold the turn into their first layer, so the data are ordinary raw-observation episodes). Each
# round all 50 envs act once and the agent takes one gradient step, in a second thread while the envs step
# (collect.overlap_updates). The paper's data: 500k per-task SAC steps per direction.
#   OMP_NUM_THREADS=1 lpdt collect -c configs/cpu/ant_dir_data.yaml
#   lpdt data info ant_dir data_dir=data/cpu-study     # returns and mean velocity along the goal per task
family: ant_dir
data_dir: data/cpu-study
collect:
  backend: multitask
  task_frame: true
  overlap_updates: true
  sac_steps: 120000         # rounds of all 50 tasks (= env steps per task)
  learning_starts: 2000
  hidden: 256
  batch_size: 256           # one minibatch drawn across all tasks
  checkpoint_every: 10000
  checkpoint_eval_episodes: 3
  episodes: 100             # per task
  prompt_episodes: 5
  rollout_noise: 0.25       # data rollouts at a quarter of the policy's std, as Cheetah-vel's and Reach's
                            # (a deliberate difference from Meta-DT's full std; docs/fidelity.md)
  qualities: [expert]       # Table 1's data
  workers: 2                # one job (one network); its updates use 2 torch threads
