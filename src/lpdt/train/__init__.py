"""The training loop every learner shares (``loop.py``): data, the learner's stages, updates, logging,
checkpoints, resume and evaluation curves. A method's losses, optimiser groups and schedule are its learner's
(``lpdt/methods/<family>/``); checkpoints are part of the run-folder protocol (``lpdt/runs/checkpoint.py``)."""
