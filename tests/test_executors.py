"""`nnpid bench --executor dask`: byte-identical to local processes, resumable across executors,
and a scheduler that cannot be used is one line, exit 2, nothing written."""

from __future__ import annotations

import socket
from collections.abc import Iterator
from pathlib import Path

import distributed
import pytest
from distributed import LocalCluster

import nnpid.bench.runner as runner
import nnpid.executors as executors
import nnpid.parallel as parallel
from nnpid.cli import main

SMALL = ["--runs", "3", "--paths", "circle", "--disturbances", "nominal,offset",
         "--controllers", "pid_tv,feedforward", "--quiet"]  # fmt: skip


@pytest.fixture(scope="module")
def scheduler() -> Iterator[str]:
    """The address of a local Dask cluster of two worker threads in this process."""
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=":0") as cluster:  # fmt: skip
        yield cluster.scheduler_address


@pytest.fixture(scope="module")
def local(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """The same bench over two local worker processes (--jobs 2)."""
    out = tmp_path_factory.mktemp("local") / "bench"
    assert main(["bench", "--out", str(out), *SMALL, "--jobs", "2"]) == 0
    return out


def test_a_dask_cluster_gives_byte_identical_results(
    tmp_path: Path, local: Path, scheduler: str
) -> None:
    out = tmp_path / "dask"
    assert main(["bench", "--out", str(out), *SMALL, "--executor", "dask",
                 "--address", scheduler]) == 0  # fmt: skip
    for name in ("results.csv", "summary.md"):
        assert (out / name).read_bytes() == (local / name).read_bytes()


def test_without_address_a_local_cluster_is_started_and_closed(
    tmp_path: Path, local: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    started: list[LocalCluster] = []

    def threads(**options: object) -> LocalCluster:  # worker threads: no process to spawn
        assert options["n_workers"] == 1 and options["threads_per_worker"] == 1
        cluster = LocalCluster(**{**options, "processes": False})  # type: ignore[arg-type]
        started.append(cluster)
        return cluster

    monkeypatch.setattr(distributed, "LocalCluster", threads)
    out = tmp_path / "dask_local"
    assert main(["bench", "--out", str(out), *SMALL, "--executor", "dask", "--jobs", "1"]) == 0
    assert (out / "results.csv").read_bytes() == (local / "results.csv").read_bytes()
    assert [c.status.name for c in started] == ["closed"]


def test_a_bench_stopped_locally_is_finished_on_dask(
    tmp_path: Path, local: Path, scheduler: str, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "resumed"
    done: list[str] = []
    real = runner.run_unit

    def stopped_after_one(bench: runner.Bench, unit: object, ref: object) -> runner.UnitResult:
        if done:
            raise KeyboardInterrupt
        done.append(unit.key)  # type: ignore[attr-defined]
        return real(bench, unit, ref)  # type: ignore[arg-type]

    monkeypatch.setattr(runner, "run_unit", stopped_after_one)
    assert main(["bench", "--out", str(out), *SMALL]) == 130
    monkeypatch.undo()
    assert not out.exists() and (tmp_path / ".resumed.bench-partial").is_dir()
    assert main(["bench", "--out", str(out), *SMALL, "--executor", "dask",
                 "--address", scheduler]) == 0  # fmt: skip
    assert (out / "results.csv").read_bytes() == (local / "results.csv").read_bytes()
    assert not (tmp_path / ".resumed.bench-partial").exists()


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])  # closed again when the block ends


def test_an_unreachable_scheduler_is_one_line_exit_2_nothing_written(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(executors, "CONNECT_TIMEOUT_S", 0.5)
    address = f"tcp://127.0.0.1:{_closed_port()}"
    out = tmp_path / "never"
    assert main(["bench", "--out", str(out), *SMALL, "--executor", "dask",
                 "--address", address]) == 2  # fmt: skip
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: --address {address}: ") and "\n" not in err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--address", "tcp://127.0.0.1:8786"], "--address needs --executor dask"),
        (["--executor", "dask", "--address", "nowhere://x"], "--address nowhere://x: "),
    ],
)
def test_bad_executor_arguments_exit_2(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], argv: list[str], message: str
) -> None:
    assert main(["bench", "--out", str(tmp_path / "x"), *SMALL, *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err and "\n" not in err
    assert list(tmp_path.iterdir()) == []


def test_a_tune_on_dask_asks_and_scores_the_same_trials(tmp_path: Path, scheduler: str) -> None:
    tiny = ["--controller", "pid_tv", "--paths", "circle", "--disturbances", "nominal",
            "--runs", "2", "--trials", "3", "--batch", "2", "--quiet"]  # fmt: skip
    assert main(["tune", "--out", str(tmp_path / "local"), *tiny]) == 0
    assert main(["tune", "--out", str(tmp_path / "dask"), *tiny, "--executor", "dask",
                 "--address", scheduler]) == 0  # fmt: skip
    trials = [(tmp_path / name / "trials.csv").read_bytes() for name in ("local", "dask")]
    assert trials[0] == trials[1]


def test_a_task_on_dask_runs_as_a_worker_so_the_engine_keeps_to_its_serial_kernel(
    scheduler: str,
) -> None:
    with executors.open_pool("dask", address=scheduler) as pool:
        assert pool.executor is not None
        assert pool.executor.submit(parallel.in_worker).result() is True
    assert not parallel.in_worker()  # only while the task ran (these workers are threads here)
