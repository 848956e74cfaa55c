"""`nnpid --help` stays light (issue 9 §2): the parser is built from name lists, and the work's
modules are imported only once the arguments are parsed. Checked by the modules a fresh
interpreter holds, never by a timing."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

HEAVY = ("numpy", "matplotlib", "numba", "scipy", "mujoco", "rosbags", "tqdm", "osqp", "pydantic")
SHOW = """
import contextlib, io, json, sys
from nnpid.__main__ import main
sys.argv = ["nnpid", *{args!r}]
with contextlib.redirect_stdout(io.StringIO()), contextlib.suppress(SystemExit):
    main()
print(json.dumps(sorted({{m.split(".")[0] for m in sys.modules}})))
"""


def _imported(*args: str) -> set[str]:
    code = SHOW.format(args=list(args))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, timeout=120)  # fmt: skip
    return set(json.loads(proc.stdout.splitlines()[-1]))


@pytest.mark.parametrize(
    "args",
    [["--help"], ["--version"], *([name, "--help"] for name in
     ("reproduce", "track", "bench", "train", "recording", "export", "doctor"))],
)  # fmt: skip
def test_help_imports_no_heavy_module(args: list[str]) -> None:
    assert not _imported(*args) & set(HEAVY)


def test_the_check_sees_a_heavy_import() -> None:
    """The check can fail: a command that does work imports numpy."""
    assert "numpy" in _imported("recording", "/nonexistent.csv")


def test_workflows_import_no_other_commands_modules() -> None:
    """reproduce and track (nnpid.workflows) do not import the bench, train, export or tune
    modules, nor rosbags (only a bag needs it)."""
    code = ("import json, sys, nnpid.workflows; "
            "print(json.dumps(sorted(sys.modules)))")  # fmt: skip
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          check=True, timeout=120)  # fmt: skip
    loaded = set(json.loads(proc.stdout.splitlines()[-1]))
    others = ("nnpid.bench.runner", "nnpid.learning.train", "nnpid.export.files",
              "nnpid.tuning", "rosbags", "nnpid.recording.bag")  # fmt: skip
    assert not loaded & set(others)
    assert "nnpid.recording.files" in loaded  # the check can fail: it sees what is imported
