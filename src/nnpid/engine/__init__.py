"""The compiled simulation engine behind :func:`nnpid.sim.simulate` (docs/engine.md).

kernels.py holds each supported law once, as numba code over M robots; loop.py decides what
runs there and runs it; cache.py reports and warms the on-disk cache of the compiled code.
"""

from nnpid.engine.cache import CacheStatus, cache_status, warm

__all__ = ["CacheStatus", "cache_status", "warm"]
