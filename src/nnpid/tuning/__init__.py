"""`nnpid tune`: a controller's gains tuned with optuna on bench cells (docs/tuning.md)."""
