"""Where the compiled engine is cached, whether the cache is warm, and how to warm it.

numba compiles the kernels (nnpid.engine.kernels) the first time they run after an install or a
change of their source, 20–60 s on a 2-core machine, and caches the machine code on disk
(``cache=True``): in ``__pycache__`` beside kernels.py, or numba's user-wide cache directory
where that is not writable, or ``NUMBA_CACHE_DIR`` if set. A process that has to compile says
so in one line on stderr first; :func:`cache_status` reports the place and state (``nnpid
doctor``), :func:`warm` compiles everything ahead (``nnpid doctor --warm``).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

_announced: set[str] = set()


def _index(dispatcher: Any) -> tuple[Path, bool]:
    """The cache folder of a cached numba dispatcher and whether it holds a current entry."""
    cache = dispatcher._cache
    try:
        warm = bool(cache._cache_file._load_index())
    except OSError:
        warm = False
    return Path(cache.cache_path), warm


def announce(dispatcher: Any) -> None:
    """One line on stderr before `dispatcher` compiles in this process (a cold cache)."""
    name = dispatcher.py_func.__name__
    if dispatcher.signatures or name in _announced:
        return
    _announced.add(name)
    path, warm = _index(dispatcher)
    if not warm:
        print(
            f"nnpid: compiling the simulation engine ({name}, once per installed version, "
            f"about a minute) into {path}",
            file=sys.stderr,
            flush=True,
        )


@dataclass(frozen=True)
class CacheStatus:
    """The engine cache's folder and, per compiled entry point, whether it is cached."""

    path: Path
    warm: dict[str, bool]


def _dispatchers() -> list[Any]:
    from nnpid.engine import kernels

    return [kernels.advance_serial, kernels.advance_parallel]


def cache_status() -> CacheStatus:
    """Where the compiled engine is cached and whether each entry point is (no compilation)."""
    found = {d.py_func.__name__: _index(d) for d in _dispatchers()}
    path = next(iter(found.values()))[0]
    return CacheStatus(path, {name: warm for name, (_, warm) in found.items()})


def warm(done: Callable[[int, int], None] | None = None) -> CacheStatus:
    """Compile (or load) every entry point now, by one short run of each, and report;
    done(i, n) after the i-th of n."""
    from nnpid.config import Config
    from nnpid.controllers.nn_pid import NnPid
    from nnpid.engine import loop
    from nnpid.plants.disturbances import make_plant
    from nnpid.sim import simulate

    config = Config()
    lap = config.reference(config.curve())
    first = slice(0, 3)  # a few steps compile (or load) each entry point as well as a lap
    ref = replace(lap, t=lap.t[first], pose=lap.pose[first], v=lap.v[first],
                  omega=lap.omega[first], kappa=lap.kappa[first], s=lap.s[first],
                  lap=lap.lap[first])  # fmt: skip
    sizes = (1, loop.PARALLEL_FROM)  # the serial kernel, then the parallel one
    for i, n_robots in enumerate(sizes, 1):
        simulate(NnPid(), make_plant("combined"), ref, n_robots=n_robots, seed=0)
        if done is not None:
            done(i, len(sizes))
    return cache_status()
