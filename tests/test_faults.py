"""Faults other than signals: a full disk, a damaged bench store, a diverged run, a bug.

The full disk is simulated by wrapping every file opened for writing (builtins.open, io.open:
pathlib, csv, matplotlib and Pillow all write through them) so that its writes raise ENOSPC,
as write(2) does, once a byte budget drawn from a seeded Generator is spent; SQLite's own
"database or disk is full" comes from a real page limit (PRAGMA max_page_count).
"""

from __future__ import annotations

import builtins
import errno
import io
import json
import os
import re
import sqlite3
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import nnpid.bench.runner as runner
import nnpid.bench.store as store
from nnpid.bench.report import write_bench_json
from nnpid.cli import main
from nnpid.controllers.mlp import Mlp
from nnpid.controllers.pid_tv import PidTvGains
from nnpid.learning.model import INPUTS, Model

BENCH = ["--runs", "2", "--paths", "circle", "--disturbances", "nominal",
         "--controllers", "pid_tv,kanayama", "--no-throughput", "--quiet"]  # fmt: skip
SQUARE = "x,y\n0,0\n1,0\n1,1\n0,1\n0,0\n"
ENOSPC = r"No space left on device \(\[Errno 28\]\)"


class FullDisk:
    """Files opened for writing share `budget` bytes; past it, a write raises ENOSPC."""

    def __init__(self, budget: float) -> None:
        self.left = budget
        self.written = 0

    def wrap(self, real: Callable[..., Any]) -> Callable[..., Any]:
        def opener(file: Any, mode: str = "r", *args: Any, **kwargs: Any) -> Any:
            handle = real(file, mode, *args, **kwargs)
            return _Limited(handle, self) if set(mode) & set("wax+") else handle

        return opener


class _Limited:
    def __init__(self, handle: Any, disk: FullDisk) -> None:
        self._handle, self._disk = handle, disk

    def write(self, data: Any) -> int:
        size = len(data)
        if size > self._disk.left:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        self._disk.left -= size
        self._disk.written += size
        return int(self._handle.write(data))

    def __enter__(self) -> _Limited:
        return self

    def __exit__(self, *exc: object) -> None:
        self._handle.close()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._handle, name)


def _disk(monkeypatch: pytest.MonkeyPatch, budget: float) -> FullDisk:
    disk = FullDisk(budget)
    monkeypatch.setattr(builtins, "open", disk.wrap(builtins.open))
    monkeypatch.setattr(io, "open", disk.wrap(io.open))
    return disk


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The uninterrupted bench."""
    out = tmp_path_factory.mktemp("reference") / "bench"
    assert main(["bench", "--out", str(out), *BENCH]) == 0
    return out


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() if p.is_file() else b"/"
            for p in sorted(folder.rglob("*"))}  # fmt: skip


def _command(name: str, folder: Path) -> list[str]:
    (folder / "square.csv").write_text(SQUARE)
    (folder / "square.toml").write_text(  # sampled every 0.5 s: the same code, cheaper
        "[path]\npoints = [[0,0],[1,0],[1,1],[0,1],[0,0]]\n[timing]\ndt = 0.5\n"
    )
    return {
        "reproduce": ["reproduce", "--config", str(folder / "square.toml"), "--quiet"],
        "track": ["track", "--points", str(folder / "square.csv"), "--controller", "pid_tv",
                  "--quiet"],
        "bench": ["bench", *BENCH],
    }[name]  # fmt: skip


@pytest.mark.parametrize("name", ["reproduce", "track", "bench"])
def test_a_full_disk_is_one_line_exit_1_and_keeps_everything_there_was(
    tmp_path: Path, name: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """The disk fills at a random byte of the outputs while an earlier nnpid folder is being
    replaced: one line naming the path and the OS error, exit 1, the old folder and the
    user's file unchanged byte for byte, no staging folder; a bench stays resumable."""
    args = _command(name, tmp_path)
    out = tmp_path / "out"
    disk = _disk(monkeypatch, float("inf"))
    assert main([args[0], "--out", str(out), *args[1:]]) == 0
    for path in out.glob("*.json"):  # .nnpid.json, metrics.json, bench.json
        _strict(path.read_text())
    (tmp_path / "mine.txt").write_text("the user's")
    before = _snapshot(tmp_path)
    budget = int(np.random.default_rng(7).integers(0, disk.written))
    disk.left = budget
    assert main([args[0], "--out", str(out), "--overwrite", *args[1:]]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {tmp_path}/"), err
    assert re.search(ENOSPC, err), err
    after = {k: v for k, v in _snapshot(tmp_path).items() if not k.startswith(".out.bench-")}
    assert after == before, budget  # a bench's store stays, for the resume
    if name == "bench":  # every unit is stored: the same command finishes once there is room
        monkeypatch.undo()
        assert main([args[0], "--out", str(out), "--overwrite", *args[1:]]) == 0
        assert (out / "results.csv").read_bytes() == before["out/results.csv"]


def test_a_full_disk_under_the_bench_store_is_one_line_and_resumes(
    tmp_path: Path, reference: Path, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    """The store cannot grow: first when it is created, then (created) at the first unit."""
    real, out = store.sqlite3.connect, tmp_path / "out"
    path = tmp_path / ".out.bench-partial" / "bench.sqlite"

    def full(*args: Any, **kwargs: Any) -> sqlite3.Connection:
        db = real(*args, **kwargs)
        pages = db.execute("PRAGMA page_count").fetchone()[0]
        db.execute(f"PRAGMA max_page_count = {max(pages, 1)}")  # no room to grow
        return db

    def interrupted(*args: Any) -> runner.UnitResult:
        raise KeyboardInterrupt

    encode = store.encode_rows

    def padded(rows: list[dict[str, Any]]) -> str:  # larger than the free space of its pages
        return encode(rows) + " " * 65536

    for stage in ("creating the store", "storing a unit"):
        monkeypatch.setattr(store.sqlite3, "connect", full)
        monkeypatch.setattr(store, "encode_rows", padded)
        assert main(["bench", "--out", str(out), *BENCH]) == 1, stage
        assert capsys.readouterr().err == f"error: {path}: database or disk is full\n", stage
        assert not out.exists()
        monkeypatch.undo()
        if stage == "creating the store":
            monkeypatch.setattr(runner, "run_unit", interrupted)
            assert main(["bench", "--out", str(out), *BENCH]) == 130  # the store, created
            monkeypatch.undo()
            capsys.readouterr()
    assert main(["bench", "--out", str(out), *BENCH]) == 0
    assert (out / "results.csv").read_bytes() == (reference / "results.csv").read_bytes()


@pytest.mark.parametrize("damage", ["truncated", "overwritten"])
def test_a_damaged_store_is_one_line_naming_it_and_overwrite_starts_over(
    tmp_path: Path, reference: Path, damage: str, monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:  # fmt: skip
    real, calls = runner.run_unit, []

    def interrupted_after_one(*args: Any) -> runner.UnitResult:
        if len(calls) == 1:
            raise KeyboardInterrupt
        calls.append(1)
        return real(*args)

    monkeypatch.setattr(runner, "run_unit", interrupted_after_one)
    out = tmp_path / "out"
    assert main(["bench", "--out", str(out), *BENCH]) == 130
    monkeypatch.undo()
    capsys.readouterr()
    path = tmp_path / ".out.bench-partial" / "bench.sqlite"
    data = path.read_bytes()
    damaged = data[: len(data) // 2] if damage == "truncated" else b"\x13" * 200 + data[200:]
    path.write_bytes(damaged)
    assert main(["bench", "--out", str(out), *BENCH]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {path}: the unfinished bench's store is damaged (")
    assert err.endswith(f"pass --overwrite (or delete {path.parent}) to start over\n")
    assert err.count("\n") == 1 and path.read_bytes() == damaged
    assert main(["bench", "--out", str(out), "--overwrite", *BENCH]) == 0
    assert (out / "results.csv").read_bytes() == (reference / "results.csv").read_bytes()
    assert not path.parent.exists()


def test_a_diverged_network_is_a_failed_run_and_writes_nothing(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """[nn_pid] learning_rate = 1e6 used to exit 0 with NaN tokens in metrics.json."""
    (tmp_path / "square.csv").write_text(SQUARE)
    (tmp_path / "lr.toml").write_text("[nn_pid]\nlearning_rate = 1e6\n")
    before = _snapshot(tmp_path)
    args = [
        "track",
        "--points",
        str(tmp_path / "square.csv"),
        "--controller",
        "nn_pid",
        "--config",
        str(tmp_path / "lr.toml"),
        "--out",
        str(tmp_path / "out"),
        "--quiet",
    ]
    assert main(args) == 1  # fmt: skip
    err = capsys.readouterr().err
    assert err.startswith("error: the run failed: nn_pid") and err.count("\n") == 1
    assert "non-finite pose or command from t = " in err
    assert _snapshot(tmp_path) == before


def _strict(text: str) -> Any:
    def reject(token: str) -> None:
        raise ValueError(f"{token} is not JSON")

    return json.loads(text, parse_constant=reject)


def test_no_json_nnpid_writes_can_hold_a_bare_nan(tmp_path: Path) -> None:
    """Strict JSON (the outputs are checked in the full-disk test): a NaN is refused."""
    with pytest.raises(ValueError):
        write_bench_json({"per_step_us": {"x": float("nan")}}, tmp_path / "nan.json")
    assert not (tmp_path / "nan.json").exists() or not (tmp_path / "nan.json").read_text()
    network = Mlp((len(INPUTS), 2, 2), ("tanh", "linear"))
    weights, biases = network.init(np.random.default_rng(3), 1)
    model = Model(network, tuple(w[0] for w in weights), tuple(b[0] for b in biases),
                  np.zeros(len(INPUTS)), np.ones(len(INPUTS)), np.ones(2), PidTvGains(),
                  info={"validation": {"r2": [float("nan"), 1.0]}})  # fmt: skip
    with pytest.raises(ValueError, match="not JSON compliant"):
        model.save(tmp_path / "model.json")
    assert not (tmp_path / "model.json").exists()
    rows = [{"settling_time_s": float("nan"), "max_position_error_m": float("inf"), "path": "p"}]
    text = store.encode_rows(rows)
    assert _strict(text) and store.decode_rows(text)[0]["path"] == "p"
    assert np.isnan(store.decode_rows(text)[0]["settling_time_s"])
    assert store.decode_rows(text)[0]["max_position_error_m"] == float("inf")


def test_a_bug_during_the_work_is_raised_with_its_traceback(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A ValueError past validation is no bad input (exit 2) but a bug: it propagates."""

    def broken(*args: object, **kwargs: object) -> object:
        raise ValueError("a bug")

    monkeypatch.setattr(runner, "simulate", broken)
    assert main(["bench", "--out", str(tmp_path / "out"), *BENCH]) == 70
    err = capsys.readouterr().err
    assert "Traceback (most recent call last)" in err and "ValueError: a bug\n" in err
    assert err.endswith("this is a bug, not a problem with your input; please report it with "
                        "the command line and the traceback above\n")  # fmt: skip
    assert not (tmp_path / "out").exists()
