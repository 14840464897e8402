"""Episode storage (Minari), dataset manifest, ratio subsets and the batch sampler."""
