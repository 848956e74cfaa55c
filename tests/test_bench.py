"""`nnpid bench`: scores against closed forms and summarize(), resume, determinism, bad input."""

from __future__ import annotations

import csv
import json
import sqlite3
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import nnpid.bench.runner as runner
from nnpid.bench.scoring import final_window, score
from nnpid.bench.suite import STANDARD, batch_seed
from nnpid.bench.throughput import measure
from nnpid.cli import main
from nnpid.config import Config
from nnpid.controllers.registry import make_controller
from nnpid.metrics import summarize
from nnpid.plants.base import PlantFailure
from nnpid.plants.disturbances import make_plant
from nnpid.plants.kinematic import KinematicPlant
from nnpid.sim import simulate
from nnpid.trajectory.paths import path_curve, path_points

SMALL = ["--runs", "3", "--paths", "circle", "--disturbances", "nominal,offset",
         "--controllers", "pid_tv,nn_pid", "--no-throughput", "--quiet"]  # fmt: skip


@pytest.fixture(scope="module")
def batch_run() -> tuple:
    config = Config()
    ref = config.reference(path_curve("circle")).laps(2)
    run = simulate(make_controller("pid_tv", config), make_plant("combined", config.robot), ref,
                   robot=config.robot, n_robots=4, seed=7)  # fmt: skip
    return config, run


def test_core_scores_equal_summarize_per_robot(batch_run: tuple) -> None:
    config, run = batch_run
    metrics, reasons = score(run, config.robot, STANDARD)
    assert reasons == [""] * 4
    for i in range(4):
        for name, value in summarize(run.robot(i)).as_dict().items():
            assert metrics[name][i] == pytest.approx(value, rel=1e-12)


def test_settling_effort_and_saturation_against_hand_computed_values(batch_run: tuple) -> None:
    config, run = batch_run
    metrics, _ = score(run, config.robot, STANDARD)
    for i in range(4):
        r = run.robot(i)
        delta = np.hypot(r.e[:, 0], r.e[:, 1])
        above = np.flatnonzero(delta >= STANDARD.settle_threshold)
        start = 0 if len(above) == 0 else above[-1] + 1
        assert metrics["settling_time_s"][i] == pytest.approx(r.t[start] - r.t[0])
        assert metrics["rms_position_error_settled_m"][i] == pytest.approx(
            np.sqrt(np.mean(delta[start:] ** 2))
        )
        assert metrics["max_position_error_final_m"][i] == pytest.approx(delta[r.lap == 1].max())
        assert metrics["control_effort_v_mps"][i] == pytest.approx(np.abs(np.diff(r.v)).sum())
        wheels = config.robot.wheel_speeds(r.v, r.omega)
        saturated = np.mean(np.abs(wheels).max(axis=1) > STANDARD.wheel_speed_limit)
        assert metrics["saturated_fraction"][i] == pytest.approx(saturated)


def test_offset_run_settles_later_than_a_nominal_one() -> None:
    config = Config()
    ref = config.reference(path_curve("circle")).laps(2)
    times = {}
    for dist in ("nominal", "offset"):
        run = simulate(make_controller("pid_tv", config), make_plant(dist, config.robot), ref,
                       robot=config.robot)  # fmt: skip
        times[dist] = score(run, config.robot, STANDARD)[0]["settling_time_s"][0]
    assert times["nominal"] == 0.0
    assert 0.5 < times["offset"] < 30.0


def test_failures_are_flagged_with_their_reason(batch_run: tuple) -> None:
    config, run = batch_run
    e = run.e.copy()
    e[1, 100:, 0] = 0.8  # robot 1 loses the path
    pose = run.pose.copy()
    pose[2, 50] = np.nan  # robot 2 has a NaN state
    solver = np.zeros(run.v.shape, dtype=bool)
    solver[3, 10] = True  # robot 3's solver failed once
    broken = replace(run, e=e, pose=pose, extra={"solver_failed": solver})
    _, reasons = score(broken, config.robot, STANDARD)
    assert reasons[0] == ""
    assert reasons[1].startswith("lost the path")
    assert reasons[2] == "non-finite state or command"
    assert reasons[3] == "solver failure"


def test_final_window_is_the_last_lap_or_the_second_half() -> None:
    assert final_window(np.array([0, 0, 1, 1, 1])).tolist() == [False, False, True, True, True]
    assert final_window(np.zeros(4, int)).tolist() == [False, False, True, True]


def test_every_controller_of_a_cell_meets_the_same_draws_and_cells_differ(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """Paired runs: the batch seed of a cell is the same for each controller, another cell's not."""
    seeds: list[int] = []
    real = runner.simulate

    def record(*args: object, **kwargs: object) -> object:
        seeds.append(kwargs["seed"])  # type: ignore[arg-type]
        return real(*args, **kwargs)  # type: ignore[arg-type]

    monkeypatch.setattr(runner, "simulate", record)
    circle = tuple(map(tuple, path_points("circle")))
    bench = runner.Bench(STANDARD, 2, 0, {"circle": circle}, ("odometry_noise", "slip"),
                         ("pid_tv", "kanayama"), Config())  # fmt: skip
    ref = Config().reference(path_curve("circle")).laps(2)
    rows = [runner.run_unit(bench, unit, ref).rows for unit in bench.units()]
    assert [u.disturbance for u in bench.units()] == ["odometry_noise"] * 2 + ["slip"] * 2
    assert seeds[0] == seeds[1] != seeds[2] == seeds[3]
    assert rows[0][0]["max_position_error_m"] != rows[1][0]["max_position_error_m"]
    seeds_all = {batch_seed(0, p, d, c) for p in ("paper", "circle") for d in ("a", "b")
                 for c in (0, 1)}  # fmt: skip
    assert len(seeds_all) == 8


def _circle_rows_on(
    monkeypatch: pytest.MonkeyPatch, wrap: Callable[[KinematicPlant], object]
) -> list[dict[str, Any]]:
    """The rows of a 2-robot pid_tv unit on the circle, its plant `wrap`ped around the
    kinematic one."""

    def make_plant(self: Config, scenario: str | None = None) -> object:
        return wrap(KinematicPlant(self.robot))

    monkeypatch.setattr(Config, "make_plant", make_plant)
    bench = runner.Bench(STANDARD, 2, 0, {"circle": ((1.0, 0.0),)}, ("nominal",), ("pid_tv",),
                         Config())  # fmt: skip
    ref = Config().reference(path_curve("circle")).laps(2)
    return runner.run_unit(bench, bench.units()[0], ref).rows


class _Wrapped:
    def __init__(self, inner: KinematicPlant) -> None:
        self.inner = inner

    def __getattr__(self, name: str) -> object:
        return getattr(self.inner, name)


def test_a_plant_failure_is_recorded_not_raised(monkeypatch: pytest.MonkeyPatch) -> None:
    class Unstable(_Wrapped):
        def step(self, v: np.ndarray, omega: np.ndarray, dt: float) -> None:
            raise PlantFailure("physics step unstable at t = 1.2 s")

    rows = _circle_rows_on(monkeypatch, Unstable)
    assert [r["failed"] for r in rows] == [True, True]
    assert rows[0]["failure_reason"] == "PlantFailure: physics step unstable at t = 1.2 s"


def test_a_robot_a_batch_plant_stopped_fails_with_its_reason(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    """The run's failures (a FailingPlant's, plants/base.py) flag their robots' rows only."""

    class StopsRobotOne(_Wrapped):
        def reset(self, pose: np.ndarray, *, seed: int | None = None) -> None:
            self.inner.reset(pose, seed=seed)
            self.failures = {1: "MuJoCo plant, robot 1, tipped over"}

    rows = _circle_rows_on(monkeypatch, StopsRobotOne)
    assert [r["failed"] for r in rows] == [False, True]
    assert [r["failure_reason"] for r in rows] == ["", "MuJoCo plant, robot 1, tipped over"]


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as f:
        return list(csv.DictReader(f))


@pytest.fixture(scope="module")
def finished(tmp_path_factory: pytest.TempPathFactory) -> Path:
    out = tmp_path_factory.mktemp("bench") / "full"
    assert main(["bench", "--out", str(out), *SMALL]) == 0
    return out


def summary_tables(folder: Path) -> int:
    return sum(line.startswith("|---") for line in (folder / "summary.md").read_text().split("\n"))


def test_bench_writes_every_output(finished: Path) -> None:
    assert {p.name for p in finished.iterdir()} == {
        "results.csv", "summary.md", "report.html", "bench.json", "config.toml", "figures",
        ".nnpid.json",
    }  # fmt: skip
    page = (finished / "report.html").read_text()
    assert page.count('<img src="data:image/png;base64,') == 2  # the box plots, embedded
    assert page.count('<table class="sortable">') == summary_tables(finished)
    rows = _rows(finished / "results.csv")
    assert len(rows) == 2 * 3 * 3  # disturbances x controllers (and feedforward) x runs
    assert {r["seed"] for r in rows} == {"0", "1", "2"}
    # feedforward alone loses the path from the offset start, and only there
    assert {(r["disturbance"], r["controller"]) for r in rows if r["failed"] == "1"} == {
        ("offset", "feedforward")
    }
    summary = (finished / "summary.md").read_text()
    assert "### circle/offset" in summary and "| nn_pid | 3 | 0 |" in summary
    doc = json.loads((finished / "bench.json").read_text())
    assert set(doc["per_step_us"]) == {"pid_tv", "nn_pid", "feedforward"}
    assert {p.name for p in (finished / "figures").iterdir()} == {"box_nominal.png",
                                                                  "box_offset.png"}  # fmt: skip
    assert not list(finished.parent.glob(".*partial"))


def test_interrupted_bench_resumes_without_recomputing_or_duplicating(
    tmp_path: Path, finished: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "resumed"
    calls: list[str] = []
    real = runner.run_unit

    def killed_after_two(bench: runner.Bench, unit: object, ref: object) -> runner.UnitResult:
        if len(calls) == 2:
            raise KeyboardInterrupt
        calls.append(unit.key)  # type: ignore[attr-defined]
        return real(bench, unit, ref)  # type: ignore[arg-type]

    monkeypatch.setattr(runner, "run_unit", killed_after_two)
    assert main(["bench", "--out", str(out), *SMALL]) == 130
    assert not out.exists()
    partial = tmp_path / ".resumed.bench-partial"
    with sqlite3.connect(partial / "bench.sqlite") as db:
        assert db.execute("SELECT COUNT(*) FROM units").fetchone() == (2,)
    done = list(calls)

    def counted(bench: runner.Bench, unit: object, ref: object) -> runner.UnitResult:
        calls.append(unit.key)  # type: ignore[attr-defined]
        return real(bench, unit, ref)  # type: ignore[arg-type]

    monkeypatch.setattr(runner, "run_unit", counted)
    assert main(["bench", "--out", str(out), *SMALL]) == 0
    assert len(calls) == 6 and not set(calls[2:]) & set(done)  # nothing computed twice
    assert (out / "results.csv").read_bytes() == (finished / "results.csv").read_bytes()
    assert (out / "summary.md").read_bytes() == (finished / "summary.md").read_bytes()
    assert not partial.exists()


def test_two_processes_give_byte_identical_results(tmp_path: Path, finished: Path) -> None:
    out = tmp_path / "jobs2"
    assert main(["bench", "--out", str(out), *SMALL, "--jobs", "2"]) == 0
    assert (out / "results.csv").read_bytes() == (finished / "results.csv").read_bytes()


def test_resume_with_other_arguments_is_refused_naming_what_differs(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "x"

    def interrupted(bench: runner.Bench, unit: object, ref: object) -> runner.UnitResult:
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "run_unit", interrupted)
    assert main(["bench", "--out", str(out), *SMALL]) == 130
    monkeypatch.undo()
    capsys.readouterr()
    store = tmp_path / ".x.bench-partial" / "bench.sqlite"
    before = store.read_bytes()
    other = [*SMALL[:1], "4", *SMALL[2:]]
    assert main(["bench", "--out", str(out), *other]) == 2
    err = capsys.readouterr().err
    assert err.startswith(f"error: {store}: an unfinished bench with other code or arguments")
    assert "(--runs (3 → 4))" in err and err.count("\n") == 1
    monkeypatch.setattr(runner, "code_hash", lambda: "0" * 64)
    assert main(["bench", "--out", str(out), *SMALL]) == 2
    assert "(nnpid source code)" in capsys.readouterr().err
    assert store.read_bytes() == before  # nothing of the earlier bench deleted
    monkeypatch.undo()
    assert main(["bench", "--out", str(out), *other, "--overwrite"]) == 0  # discards it
    assert len(_rows(out / "results.csv")) == 2 * 3 * 4 and not store.parent.exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--runs", "0"], "--runs must be >= 1"),
        (["--jobs", "0"], "--jobs must be >= 1"),
        (["--controllers", "pid_tv,lqr"], "--controllers: unknown lqr"),
        (["--paths", "moon"], "--paths: unknown moon"),
        (["--disturbances", "rain"], "--disturbances: unknown rain"),
        (["--points", "missing.csv"], "missing.csv"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], message: str
) -> None:
    out = tmp_path / "out"
    assert main(["bench", "--out", str(out), "--quiet", *args]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1
    assert not out.exists() and not list(tmp_path.iterdir())


def test_a_user_csv_path_is_benched(tmp_path: Path) -> None:
    points = tmp_path / "loop.csv"
    xy = np.array([[0, 0], [1, 0], [1.5, 0.8], [1, 1.6], [0, 1.6], [-0.5, 0.8], [0, 0]])
    points.write_text("x,y\n" + "\n".join(f"{x},{y}" for x, y in xy))
    out = tmp_path / "out"
    args = ["--runs", "1", "--paths", "circle", "--points", str(points), "--disturbances",
            "nominal", "--controllers", "pid_tv", "--no-throughput", "--quiet"]  # fmt: skip
    assert main(["bench", "--out", str(out), *args]) == 0
    assert [r["path"] for r in _rows(out / "results.csv")] == ["circle"] * 2 + ["loop"] * 2


def test_throughput_document_has_every_field() -> None:
    doc = measure(Config(), sizes=(1, 10))
    assert set(doc["nn_pid_robot_steps_per_s"]) == {"1", "10"}  # type: ignore[arg-type]
    assert doc["steps_per_run"] == Config().reference(Config().curve()).laps(2).n_samples
    assert doc["simulate_one_robot_us_per_step"] > 0  # type: ignore[operator]
    assert doc["paper_two_laps_one_robot_s"] > 0  # type: ignore[operator]


def test_a_bench_killed_after_moving_its_outputs_finishes_on_the_same_command(
    tmp_path: Path, finished: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    out = tmp_path / "late"

    def killed(self: runner.Store) -> None:
        raise KeyboardInterrupt

    monkeypatch.setattr(runner.Store, "remove", killed)
    assert main(["bench", "--out", str(out), *SMALL]) == 130
    assert (out / "results.csv").exists() and (tmp_path / ".late.bench-partial").exists()
    monkeypatch.undo()
    assert main(["bench", "--out", str(out), *SMALL]) == 0  # no --overwrite needed
    assert (out / "results.csv").read_bytes() == (finished / "results.csv").read_bytes()
    assert not (tmp_path / ".late.bench-partial").exists()


def test_unit_keys_stay_short_for_any_path_name() -> None:
    long = runner.Unit("x" * 240, "nominal", "pid_tv", 0, 0, 1)
    odd = runner.Unit("my path|v2", "nominal", "pid_tv", 0, 0, 1)
    assert len(long.key) < 80 and "|" not in odd.key and " " not in odd.key
    assert runner.Unit("circle", "nominal", "pid_tv", 3, 300, 100).key == (
        "circle__nominal__pid_tv__00003"
    )


def test_the_current_folder_is_never_an_output(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.chdir(tmp_path)
    assert main(["bench", "--out", ".", "--overwrite", *SMALL]) == 2
    assert "is the current folder" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_missing_parent_folders_are_created_and_a_file_parent_is_refused(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "new" / "deeper" / "bench"  # as the README's `--out out/paper`
    assert main(["bench", "--out", str(out), *SMALL]) == 0
    assert (out / "results.csv").exists()
    (tmp_path / "file").write_text("x")
    assert main(["bench", "--out", str(tmp_path / "file" / "bench"), *SMALL]) == 2
    assert "exists and is not a folder" in capsys.readouterr().err
