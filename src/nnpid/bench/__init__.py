"""`nnpid bench`: controllers compared over paths × disturbances × seeds (docs/benchmark.md)."""
