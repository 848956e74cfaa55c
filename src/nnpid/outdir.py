"""Output folders: nnpid replaces only folders it wrote, and only when asked (docs/reliability.md).

Every output folder carries a marker, ``.nnpid.json``: the nnpid version, the subcommand, the
date and the size and SHA-256 of every file nnpid put there. A folder may be written to when it
is missing or empty; it may be *replaced* (``--overwrite``) only when its marker lists every file
in it, unchanged. Anything else — a home folder, a repository, a folder holding one file of the
user's, an nnpid folder a user added a file to, a mount point, the root, the current folder or
one of its parents — is refused, ``--overwrite`` or not, and nothing in it is touched.

Outputs are written into a temporary sibling (:func:`staged`), created before the work starts so
that an unwritable place fails at once, and moved into place only when complete. The move is
atomic: a rename into a missing or empty folder, or an exchange of the two folders
(``renameat2(RENAME_EXCHANGE)``) for a replacement, after which the old folder is checked once
more and only then deleted (swapped back if a file of the user's appeared in it meanwhile).
SIGINT and SIGTERM are held back during the move, so an interrupt leaves the old folder or the
new one, never a mix or nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import hashlib
import json
import os
import re
import shutil
import signal
import tempfile
from collections.abc import Iterator
from contextlib import contextmanager
from datetime import UTC, datetime
from importlib.metadata import version
from pathlib import Path
from typing import Any

from nnpid.failures import BadInput, RunFailed
from nnpid.interrupts import raise_if_interrupted

MARKER = ".nnpid.json"
MARKER_VERSION = 1
_PARTIAL = ".partial"  # suffix of staging folders: .NAME.XXXXXXXX.partial
_STAGING_EXTRA = len(".") + len(".XXXXXXXX") + len(_PARTIAL)  # bytes a staging name adds
_OWNER = ".nnpid-owner"  # in a staging folder: "PID START" of the process that writes it


class OutputError(RunFailed):
    """Writing the outputs failed for an operating-system reason (disk full, permissions, ...).

    The message names the path and the OS error; nothing half-written is left behind.
    """

    def __init__(self, path: Path | str, error: OSError) -> None:
        self.path = Path(path)
        self.error = error
        reason = error.strerror or str(error)
        super().__init__(
            f"{path}: {reason} ([Errno {error.errno}])" if error.errno else f"{path}: {reason}"
        )


def resolve_out(out: Path) -> Path:
    """The folder `out` names: symlinks followed; a dangling symlink is refused (ValueError)."""
    if out.is_symlink() and not out.exists():
        raise BadInput(f"{out}: is a symbolic link to {os.readlink(out)}, which does not exist")
    try:
        return out.resolve()
    except (OSError, RuntimeError) as exc:  # a symlink loop
        raise BadInput(f"{out}: cannot be resolved ({exc})") from None


def check_out_dir(out: Path, overwrite: bool) -> Path:
    """Check before any work that `out` may receive outputs; return the folder to write.

    Raises ValueError (bad input, exit 2) with a one-line reason otherwise. Missing parent
    folders are fine: they are created when the outputs are.
    """
    target = resolve_out(out)
    label = str(out) if target == out.absolute() else f"{out} (-> {target})"
    here = Path.cwd().resolve()
    if target == here or target in here.parents:
        raise BadInput(f"{label}: is the current folder or contains it; choose another --out")
    if target.exists() and not target.is_dir():
        raise BadInput(f"{label}: exists and is not a folder")
    if target.is_dir():
        if target.parent == target or os.path.ismount(target):
            raise BadInput(f"{label}: is a mount point; choose a new folder inside it")
        problem = replace_refusal(target, overwrite)
        if problem is not None:
            raise BadInput(f"{label}: {problem}")
    parent = next(p for p in target.parents if p.exists())
    if not parent.is_dir():
        raise BadInput(f"{parent}: exists and is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise BadInput(f"{parent}: not writable, so {label} cannot be created there")
    name_max = os.pathconf(parent, "PC_NAME_MAX")
    created = [p for p in (target, *target.parents) if not p.exists()]
    if any(len(p.name.encode()) > name_max for p in created) or (
        len(target.name.encode()) + _STAGING_EXTRA > name_max
    ):
        raise BadInput(
            f"{label}: a folder name is too long for the file system here "
            f"(at most {name_max - _STAGING_EXTRA} bytes)"
        )
    return target


def replace_refusal(folder: Path, overwrite: bool) -> str | None:
    """Why the existing folder may not be replaced now (None: it may), in a few words."""
    try:
        entries = list(folder.iterdir())
    except OSError as exc:
        return f"cannot be read ({exc.strerror})"
    if not entries:
        return None
    if not (folder / MARKER).is_file():
        return (
            f"is not empty and was not written by nnpid (it has no {MARKER}); nnpid never "
            "replaces such a folder, --overwrite or not: choose a new folder"
        )
    foreign = foreign_files(folder)
    if foreign:
        shown = ", ".join(foreign[:3]) + (
            f" and {len(foreign) - 3} more" if len(foreign) > 3 else ""
        )
        return (
            f"holds files nnpid did not write or that changed since ({shown}); nnpid never "
            "replaces it: move them out first or choose a new folder"
        )
    if not overwrite:
        return "holds earlier nnpid outputs (pass --overwrite to replace them)"
    return None


def foreign_files(folder: Path) -> list[str]:
    """Paths (relative, sorted) in `folder` that its marker does not list unchanged.

    An unreadable or unknown marker makes everything foreign.
    """
    listed = _read_marker(folder / MARKER)
    found = []
    for path in sorted(folder.rglob("*")):
        rel = path.relative_to(folder).as_posix()
        if rel == MARKER:
            continue
        if path.is_symlink() or not (path.is_dir() or path.is_file()):
            found.append(rel)
        elif path.is_dir():
            if not any(f.startswith(rel + "/") for f in listed):
                found.append(rel + "/")
        elif listed.get(rel) != _fingerprint(path):
            found.append(rel)
    return found


def _read_marker(path: Path) -> dict[str, dict[str, Any]]:
    try:
        data = json.loads(path.read_text())
        if data.get("marker_version") != MARKER_VERSION or not isinstance(data["files"], dict):
            return {}
        return dict(data["files"])
    except (OSError, ValueError, KeyError, AttributeError):
        return {}


def _fingerprint(path: Path) -> dict[str, Any]:
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return {"size": path.stat().st_size, "sha256": digest.hexdigest()}


def write_marker(folder: Path, command: str, extra: dict[str, Any] | None = None) -> None:
    """Write `folder`/.nnpid.json listing every file now in `folder`."""
    files = {
        p.relative_to(folder).as_posix(): _fingerprint(p)
        for p in sorted(folder.rglob("*"))
        if p.is_file() and p.name != MARKER
    }
    document = {
        "marker_version": MARKER_VERSION,
        "nnpid": version("nnpid"),
        "command": command,
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        **(extra or {}),
        "files": files,
    }
    (folder / MARKER).write_text(json.dumps(document, indent=1, allow_nan=False) + "\n")


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def staged(out: Path, overwrite: bool, command: str) -> Iterator[Path]:
    """Yield a new temporary sibling of `out`; on success move it into place as `out`.

    `out` is the folder :func:`check_out_dir` returned. Missing parents are created (like
    ``mkdir -p``). On any exception the temporary folder is deleted and `out` is untouched; an
    OSError of the body or of the move is raised as :class:`OutputError`. When the work is done,
    `out` is checked again (a file may have appeared in it meanwhile) and replaced only if it is
    still missing, empty, or an unchanged nnpid folder and `overwrite` allows it.
    """
    tmp: Path | None = None
    try:
        try:
            out.parent.mkdir(parents=True, exist_ok=True)
            sweep_stale(out)
            with _signals_held():  # a signal now would leave the folder before tmp names it
                tmp = Path(
                    tempfile.mkdtemp(prefix=f".{out.name}.", suffix=_PARTIAL, dir=out.parent)
                )
                (tmp / _OWNER).write_text(f"{os.getpid()} {_started(os.getpid())}\n")
        except OSError as exc:
            raise OutputError(exc.filename or out.parent, exc) from None
        try:
            yield tmp
            raise_if_interrupted()  # a signal Python swallowed: the work is not to be kept
            (tmp / _OWNER).unlink()
            write_marker(tmp, command)
            os.chmod(tmp, 0o777 & ~_umask())
        except OSError as exc:  # named as the user will look for it: under `out`
            where = Path(exc.filename) if exc.filename else tmp
            shown = out / where.relative_to(tmp) if where.is_relative_to(tmp) else where
            raise OutputError(shown, exc) from None
        with _signals_held():
            _move_into_place(tmp, out, overwrite)
            shutil.rmtree(tmp, ignore_errors=True)  # the old folder, or nothing
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def _started(pid: int) -> str | None:
    """When process `pid` started (field 22 of /proc/PID/stat), None if there is no such
    process (or no /proc): with the pid, it tells a live owner from a reused pid."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[19]
    except (OSError, IndexError):
        return None


def sweep_stale(out: Path) -> None:
    """Delete the staging folders a killed run (SIGKILL) left beside `out`: only real folders
    named like nnpid's (.NAME.XXXXXXXX.partial) whose owner file names a process that is gone.
    A folder without that file, or whose owner lives, is left alone; without /proc, all are."""
    if _started(os.getpid()) is None:
        return
    name = re.compile(re.escape(f".{out.name}.") + "[a-z0-9_]{8}" + re.escape(_PARTIAL))
    try:
        entries = [e for e in out.parent.iterdir() if name.fullmatch(e.name)]
    except OSError:
        return
    for entry in entries:
        try:
            if entry.is_symlink() or not entry.is_dir():
                continue
            pid, start = (entry / _OWNER).read_text().split()
            if pid.isdigit() and _started(int(pid)) != start:
                shutil.rmtree(entry, ignore_errors=True)
        except (OSError, ValueError):
            continue


def _move_into_place(tmp: Path, out: Path, overwrite: bool) -> None:
    """Rename `tmp` to `out`, or exchange the two and delete the old one (see module doc)."""
    try:
        if not out.is_dir():
            if out.exists() or out.is_symlink():
                raise _discarded(out, "appeared during the run and is not a folder")
            os.rename(tmp, out)
            return
        problem = (
            "became a mount point" if os.path.ismount(out) else replace_refusal(out, overwrite)
        )
        if problem is not None:
            raise _discarded(out, f"changed during the run: it {problem}")
        _exchange(tmp, out)
        # tmp now holds the old folder: it is deleted only if it is still nnpid's alone.
        if replace_refusal(tmp, True) is not None:
            _exchange(tmp, out)
            raise _discarded(out, "a file appeared in it during the replacement; it was kept")
    except OSError as exc:
        raise OutputError(out, exc) from None


def _discarded(out: Path, why: str) -> OutputError:
    return OutputError(out, OSError(errno.EEXIST, f"{why}; this run's outputs were discarded"))


_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> None:
    """Atomically swap the folders `a` and `b` (Linux renameat2; elsewhere two renames)."""
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    renameat2 = getattr(libc, "renameat2", None)
    if renameat2 is not None:
        if renameat2(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE) == 0:
            return
        code = ctypes.get_errno()
        if code not in (errno.EINVAL, errno.ENOSYS):
            raise OSError(code, os.strerror(code), str(b))
    aside = a.with_name(a.name + ".swap")  # no atomic exchange here: two renames
    os.rename(b, aside)
    os.rename(a, b)
    os.rename(aside, a)


@contextmanager
def _signals_held() -> Iterator[None]:
    """Hold SIGINT and SIGTERM back (delivered on exit) while the folders are moved."""
    held = {signal.SIGINT, signal.SIGTERM}
    previous = signal.pthread_sigmask(signal.SIG_BLOCK, held)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, previous)
