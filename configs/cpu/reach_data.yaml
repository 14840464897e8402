# CPU data preset for Meta-World Reach (ml1/reach-v3: the paper's Reach-v2 is v3 in metaworld 3.x), a first
# measured candidate: expert data + prompt sets for the 20 goals (train 0-14, test 15-19).
# SAC: one goal-conditioned SAC over the 20 tasks (collect.backend=multitask, as for Cheetah-vel: the goal
# xyz is an input of actor and critics), because 20 per-task SACs cost 20 updates per round; every round all
# 20 envs act once, then one gradient step. Expert only (Table 1 uses expert data; add medium for Table 3).
# Data rollouts at a quarter of the policy's std, as for Cheetah-vel (docs/fidelity.md).
#   lpdt collect -c configs/cpu/reach_data.yaml
#   lpdt data info reach data_dir=data/cpu-study        # success rate per goal
family: reach
data_dir: data/cpu-study
collect:
  backend: multitask
  sac_steps: 30000          # rounds of all 20 tasks (= env steps per task); paper: 1M per task
  learning_starts: 1000
  hidden: 256
  batch_size: 256
  checkpoint_every: 5000
  checkpoint_eval_episodes: 2
  episodes: 50              # per task (Cheetah: 100; a Reach episode is 500 steps)
  prompt_episodes: 5
  rollout_noise: 0.25
  qualities: [expert]
  workers: 1
  references: false         # the random-policy references (600k Meta-World steps) when first asked for
