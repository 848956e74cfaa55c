"""Imitating the PID-TV offline: data set, training, the stand-alone model (docs/training.md)."""
