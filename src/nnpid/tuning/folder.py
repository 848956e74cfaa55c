"""The folder of a tune: its study (study.db, the default storage) lives there while it runs, so
that the same command goes on where it stopped, and its outputs are written there when the
trials are done, each file atomically (outdir.py's rules for everything else).

A folder may be used when it is missing or empty, or when it is a tune's (its marker says so)
holding only a tune's files: then the study goes on (`--overwrite`: it starts afresh, the
tune's files deleted first). Anything else is refused, as outdir.py refuses it.
"""

from __future__ import annotations

import json
import os
from collections.abc import Callable
from pathlib import Path

from nnpid.failures import BadInput
from nnpid.outdir import MARKER, OutputError, check_out_dir, resolve_out, write_marker

STUDY = "study.db"
OUTPUTS = ("best.toml", "report.html", "trials.csv", "history.png")
_OURS = {MARKER, STUDY, *OUTPUTS, *(f"{STUDY}-{s}" for s in ("journal", "wal", "shm"))}


def is_tune(folder: Path) -> bool:
    """Whether `folder` holds a tune's marker."""
    try:
        return bool(json.loads((folder / MARKER).read_text()).get("command") == "tune")
    except (OSError, ValueError, AttributeError):
        return False


def check_folder(out: Path, overwrite: bool) -> Path:
    """The resolved folder `out` if a tune may use it (BadInput before any work otherwise)."""
    target = resolve_out(out)
    if target.is_dir() and is_tune(target):
        foreign = sorted(p.name for p in target.iterdir() if p.name not in _OURS)
        if foreign:
            shown = ", ".join(foreign[:3])
            raise BadInput(f"{out}: holds files nnpid tune did not write ({shown}); move them "
                           "out first or choose a new folder")  # fmt: skip
        return target
    resolved = check_out_dir(out, overwrite)
    if resolved.is_dir() and any(resolved.iterdir()):
        raise BadInput(f"{out}: holds the outputs of another nnpid command; choose a new folder")
    return resolved


def prepare(folder: Path, overwrite: bool) -> None:
    """Create `folder` with its marker (a fresh tune's), or with `overwrite` empty a tune's."""
    try:
        if overwrite and folder.is_dir():
            for name in _OURS:
                (folder / name).unlink(missing_ok=True)
        folder.mkdir(parents=True, exist_ok=True)
        if not (folder / MARKER).exists():
            write_marker(folder, "tune")
    except OSError as exc:
        raise OutputError(exc.filename or folder, exc) from None


def replace_file(path: Path, write: Callable[[Path], object]) -> None:
    """Call write(tmp) for a sibling temporary file, then move it onto `path` at once."""
    tmp = path.with_name(f".{path.stem}.partial{path.suffix}")  # its suffix kept: its format
    try:
        write(tmp)
        os.replace(tmp, path)
    except OSError as exc:
        raise OutputError(exc.filename or path, exc) from None
    finally:
        tmp.unlink(missing_ok=True)
