"""An earlier commit's module loaded from a file, for the benchmarks' --before options
(`git show REV:src/nnpid/PATH.py > FILE`): measured beside this version, interleaved."""

from __future__ import annotations

import importlib.util
from types import ModuleType


def load_module(path: str, name: str) -> ModuleType:
    """The module in the file `path`, imported as `name` (beside this version's)."""
    spec = importlib.util.spec_from_file_location(name, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module
