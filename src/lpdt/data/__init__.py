"""Episode storage (Minari), the dataset manifest and its checksums, ratio subsets, importers and export, the
normalised-score references, and the array helpers every learner shares (``arrays.py``: state normalisation,
returns-to-go, numpy -> torch). Each method's batch sampler is in its package (``lpdt/methods/<family>/``)."""
