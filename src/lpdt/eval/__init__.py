"""Evaluation on the unseen test tasks through the run's learner (``evaluate.py``: prompts, policy, batched
rollout, references, the eval file) and episode videos (``video.py``). The batched rollout itself and the random
policy are ``lpdt/envs/rollout.py``; the methods' policies are in their packages."""
