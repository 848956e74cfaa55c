"""SIGINT, SIGTERM and SIGKILL at any moment, and a second process on the same --out.

Each command runs in a forked child (the imports are already done, so a trial costs only its
work); the test sends the signal once the child handles SIGTERM (/proc/PID/status), at a moment
drawn from a seeded Generator. Linux only (/proc, fork).
"""

from __future__ import annotations

import fcntl
import os
import signal
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from conftest import fork_child, wait_child

import nnpid.bench.runner as runner
from nnpid.bench.suite import STANDARD
from nnpid.cli import main
from nnpid.config import Config
from nnpid.interrupts import raise_if_interrupted, signals_as_exceptions
from nnpid.trajectory.paths import path_curve, path_points

pytestmark = pytest.mark.skipif(sys.platform != "linux", reason="needs /proc and fork")

BENCH = ["--runs", "2", "--paths", "circle", "--disturbances", "nominal",
         "--controllers", "pid_tv,kanayama,rpp", "--no-throughput", "--quiet"]  # fmt: skip
SQUARE = "x,y\n0,0\n1,0\n1,1\n0,1\n0,0\n"
DEADLINE_S = 120.0  # a safety net against a hung child, never a measured duration


def _start(argv: list[str], log: Path) -> int:
    """Fork a child that runs `nnpid argv` with stdout and stderr to `log`; its pid."""
    return fork_child(lambda: main(argv), log)


def _status(pid: int) -> int:
    """The exit status of child `pid` (negative: the signal that killed it)."""
    return wait_child(pid)


def _until(condition: object, what: str) -> None:
    deadline = time.monotonic() + DEADLINE_S
    while not condition():  # type: ignore[operator]
        if time.monotonic() > deadline:
            raise AssertionError(f"gave up waiting for {what}")
        time.sleep(0.005)


def _handles_sigterm(pid: int) -> bool:
    """Whether `pid` has a SIGTERM handler installed (bit 15 of SigCgt)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            return bool(int(line.split()[1], 16) >> (signal.SIGTERM - 1) & 1)
    return False


def _children(pid: int) -> list[int]:
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except (OSError, IndexError):
            continue
        if int(fields[1]) == pid:
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state not in ("Z", "X")


def _entries(folder: Path) -> set[str]:
    return {p.name for p in folder.iterdir()}


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The uninterrupted bench."""
    out = tmp_path_factory.mktemp("reference") / "bench"
    assert main(["bench", "--out", str(out), *BENCH]) == 0
    return out


@pytest.fixture()
def rng() -> Iterator[np.random.Generator]:
    yield np.random.default_rng(20240611)


@pytest.mark.parametrize("command", ["reproduce", "track", "bench"])
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_gives_one_line_its_status_and_no_partial_output(
    tmp_path: Path, command: str, signum: int, rng: np.random.Generator
) -> None:
    runs = tmp_path / "runs"
    runs.mkdir()
    out = runs / "out"
    args = {"reproduce": ["reproduce", "--quiet"],
            "track": ["track", "--points", str(tmp_path / "square.csv"), "--controller",
                      "pid_tv,nn_pid", "--quiet"],
            "bench": ["bench", *BENCH, "--jobs", "2"]}[command]  # fmt: skip
    (tmp_path / "square.csv").write_text(SQUARE)
    log = tmp_path / "log"
    pid = _start([*args[:1], "--out", str(out), *args[1:]], log)
    _until(lambda: _handles_sigterm(pid), "the child's signal handlers")
    if command == "bench":
        _until(lambda: len(_children(pid)) == 2, "the bench's two workers")
        workers = _children(pid)
    time.sleep(rng.uniform(0.0, 0.3))
    os.kill(pid, signum)
    assert _status(pid) == 128 + signum
    hint = ": run the same command again to resume" if command == "bench" else ""
    assert log.read_text() == f"interrupted{hint}\n"
    assert not out.exists()
    if command == "bench":
        assert _entries(runs) == {".out.bench-partial"}  # the store, for the resume
        _until(lambda: not any(map(_alive, workers)), "the workers to end")
    else:
        assert _entries(runs) == set()


def test_bench_killed_at_random_moments_resumes_to_identical_results(
    tmp_path: Path, reference: Path, rng: np.random.Generator
) -> None:
    """kill -9 at ≥ 20 random moments of a small bench; each chain of resumes ends with the
    uninterrupted bench's results.csv and summary.md, byte for byte, and nothing else left."""
    log = tmp_path / "log"
    start = time.monotonic()
    assert _status(_start(["bench", "--out", str(tmp_path / "timed"), *BENCH], log)) == 0
    span = time.monotonic() - start  # kill moments are drawn over one whole bench
    kills = chains = 0
    while kills < 20:
        chains += 1
        folder = tmp_path / f"chain{chains}"
        folder.mkdir()
        out, store = folder / "bench", folder / ".bench.bench-partial"

        def finished(out: Path = out, store: Path = store) -> bool:  # a kill may come late
            return out.exists() and not (store / "bench.sqlite").exists()

        for _ in range(6):
            pid = _start(["bench", "--out", str(out), *BENCH], log)
            time.sleep(rng.uniform(0.0, span))
            os.kill(pid, signal.SIGKILL)
            status = _status(pid)
            assert status in (0, -signal.SIGKILL), log.read_text()
            kills += status != 0
            if finished():
                break
        if not finished():
            assert _status(_start(["bench", "--out", str(out), *BENCH], log)) == 0, log.read_text()
        for name in ("results.csv", "summary.md"):
            assert (out / name).read_bytes() == (reference / name).read_bytes()
        # Each resume deletes the staging folders of killed runs; what a kill can leave in the
        # instant between two steps: an empty staging folder, or the store's folder with only
        # its lock file once the bench was done.
        for left in (folder / n for n in _entries(folder) - {"bench"}):
            assert (
                left.name.endswith(".partial")
                and not any(left.iterdir())
                or (left == store and _entries(store) <= {"lock"})
            ), _entries(left)


def test_a_second_bench_on_the_same_out_is_refused_while_the_first_runs_and_resumes_after(
    tmp_path: Path, reference: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "bench"
    lock = tmp_path / ".bench.bench-partial" / "lock"

    def held() -> bool:
        if not lock.exists():
            return False
        with lock.open() as f:
            try:
                fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                return True
            fcntl.flock(f, fcntl.LOCK_UN)
            return False

    first = _start(["bench", "--out", str(out), *BENCH], tmp_path / "log")
    _until(held, "the first bench to hold its store")
    before = {p.name: p.read_bytes() for p in lock.parent.iterdir() if p.name != "lock"}
    assert main(["bench", "--out", str(out), *BENCH]) == 2
    err = capsys.readouterr().err
    assert err == (
        f"error: {out}: another nnpid bench (pid {first}) is running on it; wait for it to "
        "finish or stop it (a stopped bench resumes on the same command)\n"
    )
    os.kill(first, signal.SIGKILL)
    assert _status(first) == -signal.SIGKILL
    after = {p.name: p.read_bytes() for p in lock.parent.iterdir() if p.name != "lock"}
    assert set(before) <= set(after) or not out.exists()
    if not out.exists() or lock.parent.exists():
        assert main(["bench", "--out", str(out), *BENCH]) == 0
    assert (out / "results.csv").read_bytes() == (reference / "results.csv").read_bytes()


def test_workers_die_with_a_killed_bench(tmp_path: Path, reference: Path) -> None:
    out = tmp_path / "bench"
    pid = _start(["bench", "--out", str(out), *BENCH, "--jobs", "2"], tmp_path / "log")
    _until(lambda: len(_children(pid)) == 2, "the bench's two workers")
    workers = _children(pid)
    os.kill(pid, signal.SIGKILL)
    assert _status(pid) == -signal.SIGKILL
    _until(lambda: not any(map(_alive, workers)), "the workers to end")
    assert main(["bench", "--out", str(out), *BENCH]) == 0
    assert (out / "results.csv").read_bytes() == (reference / "results.csv").read_bytes()


@pytest.mark.parametrize("bug", [ValueError, TypeError, ArithmeticError, np.linalg.LinAlgError])
def test_a_bug_in_a_run_is_raised_not_recorded(
    monkeypatch: pytest.MonkeyPatch, bug: type[Exception]
) -> None:
    """Only physical failures are recorded as failed runs (test_bench has PlantFailure's)."""

    def broken(*args: object, **kwargs: object) -> object:
        raise bug("a bug")

    monkeypatch.setattr(runner, "simulate", broken)
    config = Config()
    bench = runner.Bench(STANDARD, 1, 0, {"circle": tuple(map(tuple, path_points("circle")))},
                         ("nominal",), ("pid_tv",), config)  # fmt: skip
    ref = config.reference(path_curve("circle"))
    with pytest.raises(bug, match="a bug"):
        runner.run_unit(bench, bench.units()[0], ref)


def test_an_interrupt_while_the_arguments_are_parsed_is_one_line(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    """A signal can arrive as soon as the handlers are set, before the subcommand is known."""
    import nnpid.cli as cli

    class Interrupted:
        def parse_args(self, argv: object) -> None:
            raise KeyboardInterrupt

    monkeypatch.setattr(cli, "_parser", Interrupted)
    assert cli.main(["reproduce", "--out", "unused"]) == 130
    assert capsys.readouterr().err == "interrupted\n"


def test_a_signal_python_swallows_is_raised_again_silently(capsys) -> None:
    """A signal whose exception lands in a __del__ ("Exception ignored in …") is not lost: no
    message, and raise_if_interrupted (before outputs are moved into place) raises it again."""

    class Dropped:
        def __del__(self) -> None:
            os.kill(os.getpid(), signal.SIGINT)
            for _ in range(10_000):  # the handler runs here, inside __del__
                pass

    with signals_as_exceptions():
        Dropped()  # deleted at once: its __del__ swallows the KeyboardInterrupt
        with pytest.raises(KeyboardInterrupt):
            raise_if_interrupted()
    raise_if_interrupted()  # outside the block: forgotten
    assert "Exception ignored" not in capsys.readouterr().err
