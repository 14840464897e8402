# CPU data preset for the Cheetah study: Cheetah-vel medium + expert + prompt sets for all
# 50 velocities, sized for under 45 minutes on 2 cores (measured: docs/results.md).
# SAC: one task-conditioned SAC over the 50 tasks (collect.backend=multitask; the target velocity is an
# input of actor and critics, minibatches drawn across tasks), because 50 per-task SACs at a laptop's
# budget stand still (docs/results.md). 150k steps: every step all 50 envs act once, then one gradient
# step, so 7.5M transitions and 150k updates in all (paper: 500k per-task SAC steps per task).
#   lpdt collect -c configs/cpu/cheetah_vel_data.yaml
#   lpdt data info cheetah_vel data_dir=data/cpu-study      # returns and mean |v - v*| per task
family: cheetah_vel
data_dir: data/cpu-study
collect:
  backend: multitask
  sac_steps: 150000         # rounds of all 50 tasks (= env steps per task)
  learning_starts: 2000
  hidden: 256
  batch_size: 256           # one minibatch drawn across all tasks
  checkpoint_every: 15000
  checkpoint_eval_episodes: 3
  episodes: 100             # per task and quality
  prompt_episodes: 5
  rollout_noise: 0.25       # data rollouts at a quarter of the policy's std: a deliberate difference from
                            # Meta-DT (full std), since at fixed alpha 0.2 the noise alone costs 0.12-0.16 m/s
                            # of tracking (docs/results.md, docs/fidelity.md)
  qualities: [medium, expert]
  workers: 2                # one job (one network); its updates use 2 torch threads
