"""The crash-safe store of an unfinished bench: one SQLite file, one transaction per unit.

It lives in a hidden sibling of the output folder, ``.<out>.bench-partial/``: ``bench.sqlite``
(WAL journal, ``synchronous = FULL``: a unit is either wholly stored or absent, whenever the
process dies, even by SIGKILL or power loss) and ``lock``, held with ``flock`` while a bench
runs so that a second process on the same ``--out`` is refused; the kernel releases it when the
process dies, however it dies. The store's manifest says what produced the results: the nnpid
version, a hash of the package's source files, the versions of the numerical libraries, and
every argument and configuration value. A bench started again with the same manifest loads the
stored units and computes only the others; with another one it is refused, naming what differs.
"""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import math
import os
import shutil
import sqlite3
from functools import cache
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import nnpid
from nnpid.bench.scoring import METRICS
from nnpid.failures import BadInput
from nnpid.outdir import OutputError

LIBRARIES = ("numpy", "scipy", "numba", "osqp", "mujoco")  # their versions change results
_SCHEMA = """
CREATE TABLE manifest (id INTEGER PRIMARY KEY CHECK (id = 1), document TEXT NOT NULL);
CREATE TABLE units (key TEXT PRIMARY KEY, rows TEXT NOT NULL, seconds REAL NOT NULL,
                    robot_steps INTEGER NOT NULL);
CREATE TABLE staging (name TEXT PRIMARY KEY);
"""
# How the top-level manifest entries are named to the user.
_NAMES = {"nnpid": "nnpid version", "code": "nnpid source code", "libraries": "library versions",
          "suite": "--suite", "runs": "--runs", "seed": "--seed", "paths": "--paths/--points",
          "disturbances": "--disturbances", "controllers": "--controllers",
          "config": "--config/--seed/--plant"}  # fmt: skip
_HELD: set[int] = set()  # lock descriptors of this process: a forked worker closes its copies


def _close_held_locks() -> None:
    for fd in _HELD:
        os.close(fd)
    _HELD.clear()


os.register_at_fork(after_in_child=_close_held_locks)


class StoreError(BadInput):
    """The store cannot be used as it is (busy, other manifest, damaged); the message says why
    and what to do."""


@cache
def code_hash() -> str:
    """SHA-256 of the nnpid package's source files (their relative paths and bytes)."""
    root = Path(nnpid.__file__).parent
    digest = hashlib.sha256()
    for path in sorted(p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
        digest.update(path.relative_to(root).as_posix().encode() + b"\0")
        digest.update(path.read_bytes() + b"\0")
    return digest.hexdigest()


def library_versions() -> dict[str, str | None]:
    """The installed versions of LIBRARIES (None: not installed)."""
    found: dict[str, str | None] = {}
    for name in LIBRARIES:
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            found[name] = None
    return found


def partial_root(out: Path) -> Path:
    return out.parent / f".{out.name}.bench-partial"


def differences(stored: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """What differs between two manifests, e.g. ``--runs (3 → 5)``, in manifest order."""
    found = []
    for key in dict.fromkeys([*current, *stored]):
        a, b = stored.get(key), current.get(key)
        if a == b:
            continue
        name = _NAMES.get(key, key)
        leaves = [(p, x, y) for p, x, y in _leaves(a, b, "") if x != y]
        if key == "code" or not leaves:
            found.append(name)
            continue
        shown = ", ".join(f"{p.lstrip('.')} {_short(x)} → {_short(y)}".lstrip()
                          for p, x, y in leaves[:2])  # fmt: skip
        more = f" and {len(leaves) - 2} more" if len(leaves) > 2 else ""
        found.append(f"{name} ({shown}{more})")
    return found


def _leaves(a: Any, b: Any, prefix: str) -> list[tuple[str, Any, Any]]:
    if isinstance(a, dict) and isinstance(b, dict):
        keys = dict.fromkeys([*a, *b])
        return [leaf for k in keys for leaf in _leaves(a.get(k), b.get(k), f"{prefix}.{k}")]
    return [(prefix, a, b)]


def _short(value: Any) -> str:
    text = json.dumps(value)
    return text if len(text) <= 24 else text[:21] + "..."


def encode_rows(rows: list[dict[str, Any]]) -> str:
    """Rows as strict JSON: a non-finite metric (a run that never settled) as "nan"/"inf"."""
    clean = [{k: repr(v) if k in METRICS and not math.isfinite(v) else v for k, v in r.items()}
             for r in rows]  # fmt: skip
    return json.dumps(clean, allow_nan=False)


def decode_rows(text: str) -> list[dict[str, Any]]:
    rows: list[dict[str, Any]] = json.loads(text)
    return [{k: float(v) if k in METRICS else v for k, v in r.items()} for r in rows]


class Store:
    """The unfinished bench of `out`, locked by this process until :meth:`close`.

    Raises StoreError if another process holds it, or (unless `discard`) if it was started with
    another manifest or is damaged; with `discard`, such a store is deleted and started afresh.
    """

    def __init__(self, out: Path, manifest: dict[str, Any], discard: bool = False) -> None:
        self.root = partial_root(out)
        self.path = self.root / "bench.sqlite"
        self.parent = out.parent
        try:
            self.lock = _lock(self.root, out)
        except OSError as exc:
            raise OutputError(exc.filename or self.root, exc) from None
        self.db: sqlite3.Connection | None = None
        try:
            self._open(_plain(manifest), discard)
            self._sweep()
        except sqlite3.OperationalError as exc:  # cannot create or write it: disk full, ...
            self.close()
            raise OutputError(self.path, OSError(str(exc))) from None
        except BaseException:
            self.close()
            raise

    def _open(self, manifest: dict[str, Any], discard: bool) -> None:
        problem, stored = None, None
        try:
            self.db = _connect(self.path)
            stored = _manifest(self.db)
            if stored is not None and stored != manifest:
                problem = (
                    "an unfinished bench with other code or arguments is there ("
                    + "; ".join(differences(stored, manifest))
                    + "); rerun it with the same ones to finish it, or pass --overwrite to "
                    "start over"
                )
        except sqlite3.OperationalError:  # it cannot be opened or written (see __init__)
            raise
        except (sqlite3.DatabaseError, ValueError) as exc:
            problem = (
                f"the unfinished bench's store is damaged ({exc}); pass --overwrite (or delete "
                f"{self.root}) to start over"
            )
        if problem is not None:
            if not discard:
                raise StoreError(f"{self.path}: {problem}")
            self._drop_files()
            self.db = _connect(self.path)
        assert self.db is not None
        if problem is not None or stored is None:
            with self.db:  # one transaction: a store has its tables and manifest, or nothing
                self.db.execute("BEGIN IMMEDIATE")
                for statement in filter(str.strip, _SCHEMA.split(";")):
                    self.db.execute(statement)
                self.db.execute("INSERT INTO manifest VALUES (1, ?)",
                                (json.dumps(manifest, allow_nan=False),))  # fmt: skip

    def note_staging(self, folder: Path) -> None:
        """Remember the bench's staging folder: if this process is killed while it writes its
        outputs, the next bench on the same --out deletes that folder."""
        assert self.db is not None
        try:
            self.db.execute("INSERT OR IGNORE INTO staging VALUES (?)", (folder.name,))
        except sqlite3.OperationalError as exc:
            raise OutputError(self.path, OSError(str(exc))) from None

    def _sweep(self) -> None:
        """Delete the staging folders of killed benches on this --out (we hold the lock)."""
        assert self.db is not None
        for (name,) in self.db.execute("SELECT name FROM staging").fetchall():
            shutil.rmtree(self.parent / name, ignore_errors=True)
        self.db.execute("DELETE FROM staging")

    def __enter__(self) -> Store:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def results(self) -> dict[str, tuple[list[dict[str, Any]], float, int]]:
        """Every stored unit: key -> (rows, seconds, robot_steps)."""
        assert self.db is not None
        try:
            cursor = self.db.execute("SELECT key, rows, seconds, robot_steps FROM units")
            return {k: (decode_rows(r), s, n) for k, r, s, n in cursor}
        except (sqlite3.DatabaseError, ValueError, KeyError) as exc:
            raise StoreError(
                f"{self.path}: the unfinished bench's store is damaged ({exc}); pass "
                f"--overwrite (or delete {self.root}) to start over"
            ) from None

    def save(self, key: str, rows: list[dict[str, Any]], seconds: float, steps: int) -> None:
        """Store one unit in one transaction (committed, on disk, when this returns)."""
        assert self.db is not None
        try:
            self.db.execute("INSERT INTO units VALUES (?, ?, ?, ?)",
                            (key, encode_rows(rows), seconds, steps))  # fmt: skip
        except sqlite3.OperationalError as exc:  # e.g. "database or disk is full"
            raise OutputError(self.path, OSError(str(exc))) from None

    def close(self) -> None:
        """Close the database and release the lock (the store stays, for a resume)."""
        if self.db is not None:
            self.db.close()
            self.db = None
        if self.lock in _HELD:
            _HELD.discard(self.lock)
            os.close(self.lock)

    def remove(self) -> None:
        """Delete the store (the bench is finished), then release the lock."""
        self._drop_files()
        (self.root / "lock").unlink(missing_ok=True)
        with contextlib.suppress(OSError):  # something else is in there: leave it
            self.root.rmdir()
        self.close()

    def _drop_files(self) -> None:
        if self.db is not None:
            self.db.close()
            self.db = None
        for suffix in ("", "-wal", "-shm", "-journal"):
            Path(f"{self.path}{suffix}").unlink(missing_ok=True)


def unfinished(out: Path, manifest: dict[str, Any]) -> bool:
    """Whether `out` has an unfinished bench with exactly this manifest (read, never locked)."""
    path = partial_root(out) / "bench.sqlite"
    if not path.exists():
        return False
    try:
        db = sqlite3.connect(f"{path.as_uri()}?mode=ro", uri=True)
        try:
            return _manifest(db) == _plain(manifest)
        finally:
            db.close()
    except (sqlite3.DatabaseError, ValueError):
        return False


def _connect(path: Path) -> sqlite3.Connection:
    db = sqlite3.connect(path, isolation_level=None)  # autocommit: a statement, a transaction
    db.execute("PRAGMA journal_mode = WAL")
    db.execute("PRAGMA synchronous = FULL")
    result = db.execute("PRAGMA quick_check").fetchone()
    if result != ("ok",):
        raise sqlite3.DatabaseError(f"integrity check: {result[0] if result else 'no answer'}")
    return db


def _manifest(db: sqlite3.Connection) -> dict[str, Any] | None:
    """The stored manifest (None: an empty database; ValueError: tables without one)."""
    tables = {name for (name,) in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    if not tables:
        return None
    row = db.execute("SELECT document FROM manifest WHERE id = 1").fetchone()
    if row is None or not {"units", "staging"} <= tables:
        raise ValueError("no manifest")
    document = json.loads(row[0])
    if not isinstance(document, dict):
        raise ValueError("the manifest is not a JSON object")
    return document


def _plain(manifest: dict[str, Any]) -> dict[str, Any]:
    """`manifest` as it reads back from JSON (tuples become lists)."""
    plain: dict[str, Any] = json.loads(json.dumps(manifest, allow_nan=False))
    return plain


def _lock(root: Path, out: Path) -> int:
    """An exclusive flock on root/lock, held by this process (StoreError if another holds it)."""
    while True:
        root.mkdir(parents=True, exist_ok=True)
        fd = os.open(root / "lock", os.O_RDWR | os.O_CREAT, 0o666)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip() or "?"
            os.close(fd)
            raise StoreError(
                f"{out}: another nnpid bench (pid {holder}) is running on it; wait for it to "
                "finish or stop it (a stopped bench resumes on the same command)"
            ) from None
        try:
            current = os.stat(root / "lock").st_ino == os.fstat(fd).st_ino
        except FileNotFoundError:
            current = False
        if current:  # not a lock file its holder removed while we opened it
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
            _HELD.add(fd)
            return fd
        os.close(fd)
