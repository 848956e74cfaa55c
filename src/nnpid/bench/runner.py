"""Run a bench: units of work over a pool, each finished unit saved at once (resumable).

Finished units go to the bench's store (bench/store.py: SQLite, one transaction per unit, locked
against a second process). Started again with the same arguments and code, a bench loads them
and computes only the others. When every unit is done the outputs are written to a temporary
sibling, moved into place, and the store is removed. The pool (executors.py) is this process,
parallel.py's worker processes (they stop with the parent) or a Dask cluster.
"""

from __future__ import annotations

import os
import time
from collections import Counter
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, wait
from dataclasses import asdict, dataclass, replace
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np

from nnpid.bench.report import (
    write_bench_json,
    write_box_plots,
    write_report,
    write_results,
    write_summary,
)
from nnpid.bench.scoring import score
from nnpid.bench.store import Store, code_hash, library_versions
from nnpid.bench.suite import Suite, Unit, batch_seed, reference, units
from nnpid.bench.throughput import measure
from nnpid.budget import BUDGET
from nnpid.config import Config
from nnpid.controllers.registry import make_controller
from nnpid.executors import Pool
from nnpid.interrupts import raise_if_interrupted
from nnpid.outdir import staged
from nnpid.parallel import POLL_S
from nnpid.plants.base import Plant, PlantFailure
from nnpid.provenance import model_sha256
from nnpid.report.outputs import provenance_markdown
from nnpid.sim import Run, simulate
from nnpid.trajectory.reference import Reference


@dataclass(frozen=True)
class Bench:
    """Everything that determines a bench's results (its manifest)."""

    suite: Suite
    runs: int
    seed: int
    paths: dict[str, tuple[tuple[float, float], ...]]  # name -> way-points
    disturbances: tuple[str, ...]
    controllers: tuple[str, ...]
    config: Config

    def manifest(self) -> dict[str, Any]:
        """What the results depend on: code, library versions, arguments, configuration."""
        model = self.config.model  # a trained network (nn_pid_frozen) is identified by content
        extra = {} if model is None else {"model_sha256": model_sha256(model)}
        return {
            **extra,
            "nnpid": version("nnpid"),
            "code": code_hash(),
            "libraries": library_versions(),
            "suite": asdict(self.suite),
            "runs": self.runs,
            "seed": self.seed,
            "paths": {name: [list(p) for p in pts] for name, pts in self.paths.items()},
            "disturbances": list(self.disturbances),
            "controllers": list(self.controllers),
            "config": asdict(replace(self.config, budget=BUDGET)),  # the budget changes no result
        }

    def references(self) -> dict[str, Reference]:
        """Each path's reference (ValueError for a path the timing law cannot drive, or whose
        runs would exceed the work budget: checked before it is sampled)."""
        runs = Counter[str]()
        for unit in self.units():
            runs[unit.path] += unit.count
        return {name: reference(self.config, np.array(pts), self.suite.laps, runs[name],
                                f"bench --runs {self.runs}: {runs[name]} runs on path {name}")
                for name, pts in self.paths.items()}  # fmt: skip

    def units(self) -> list[Unit]:
        return units(self.suite, self.runs, tuple(self.paths), self.disturbances,
                     self.controllers)  # fmt: skip


@dataclass(frozen=True)
class UnitResult:
    """The rows of one unit and what it cost (the cost goes to bench.json, never results.csv)."""

    rows: list[dict[str, Any]]
    seconds: float
    robot_steps: int


def run_unit(bench: Bench, unit: Unit, ref: Reference) -> UnitResult:
    """Simulate one unit's batch and score each run.

    A physical failure is recorded, never raised: a plant that cannot go on (PlantFailure), or,
    from score(), a lost path, a non-finite signal or a solver failure. Any other exception is
    a bug and propagates with its traceback.
    """
    config = bench.config
    plant = config.make_plant(unit.disturbance)
    start = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            run = _simulate(bench, unit, ref, plant, telemetry=False)
        metrics, reasons = score(run, config.robot, bench.suite)
        for i, why in run.failures.items():  # robots a batch plant stopped
            reasons[i] = why
    except PlantFailure as exc:
        message = f"{type(exc).__name__}: {exc}".splitlines()[0]
        metrics = {}
        reasons = [message] * unit.count
    seconds = time.perf_counter() - start
    rows = []
    for i, reason in enumerate(reasons):
        row: dict[str, Any] = {
            "suite": bench.suite.name,
            "suite_version": bench.suite.version,
            "scenario": f"{unit.path}/{unit.disturbance}",
            "path": unit.path,
            "disturbance": unit.disturbance,
            "controller": unit.controller,
            "seed": unit.first + i,
        }
        for name, values in metrics.items():
            row[name] = float(values[i])
        row["failed"] = bool(reason)
        row["failure_reason"] = reason
        rows.append(row)
    return UnitResult(rows, seconds, unit.count * ref.n_samples)


def _simulate(
    bench: Bench, unit: Unit, ref: Reference, plant: Plant, telemetry: bool = True
) -> Run:
    """The batch of one unit: its controller on `plant`, seeded by the unit's batch seed (the
    scores need no telemetry but a solver's failure flags, which the Python path records)."""
    controller = make_controller(unit.controller, bench.config)
    seed = batch_seed(bench.seed, unit.path, unit.disturbance, unit.chunk)
    return simulate(controller, plant, ref, robot=bench.config.robot, n_robots=unit.count,
                    seed=seed, telemetry=telemetry)  # fmt: skip


def first_run(bench: Bench) -> Run:
    """The first run of results.csv (the first path, disturbance and controller, seed 0),
    simulated again as in its unit: the same batch and seed, so the same run (`--record`)."""
    unit = bench.units()[0]
    ref = bench.references()[unit.path]
    return _simulate(bench, unit, ref, bench.config.make_plant(unit.disturbance)).robot(0)


Tick = Callable[[int], None]


def execute(bench: Bench, store: Store, pool: Pool, tick: Tick | None = None) -> list[UnitResult]:
    """Every unit's result in bench order: loaded from `store` if done, else computed in `pool`
    and saved.

    tick(n) is called with the robot-steps of each unit as it finishes (loaded ones included).
    """
    refs = bench.references()
    todo = bench.units()
    results = {key: UnitResult(*stored) for key, stored in store.results().items()}
    pending = [unit for unit in todo if unit.key not in results]
    if tick is not None:
        for unit in todo:
            if unit.key in results:
                tick(results[unit.key].robot_steps)
    for unit, result in compute(bench, pending, refs, pool):
        store.save(unit.key, result.rows, result.seconds, result.robot_steps)
        results[unit.key] = result
        if tick is not None:
            tick(result.robot_steps)
    return [results[unit.key] for unit in todo]


def compute(
    bench: Bench, pending: list[Unit], refs: dict[str, Reference], pool: Pool
) -> Iterator[tuple[Unit, UnitResult]]:
    """Each unit of `pending` with its result, in the order they finish (in `pool`)."""
    if pool.executor is None:
        for unit in pending:
            yield unit, run_unit(bench, unit, refs[unit.path])
            raise_if_interrupted()
        return
    futures: dict[Future[UnitResult], Unit] = {}
    queue = iter(pending)
    # Keep a few units per worker in flight: finished units are saved as they arrive.
    for unit in queue:
        futures[pool.executor.submit(run_unit, bench, unit, refs[unit.path])] = unit
        if len(futures) >= 2 * pool.workers:
            break
    while futures:
        done, _ = wait(futures, timeout=POLL_S, return_when=FIRST_COMPLETED)
        raise_if_interrupted()
        for future in done:
            unit = futures.pop(future)
            yield unit, future.result()
            following = next(queue, None)
            if following is not None:
                submitted = pool.executor.submit(run_unit, bench, following, refs[following.path])
                futures[submitted] = following


def per_step_us(bench: Bench, results: list[UnitResult]) -> dict[str, float]:
    """Wall time per robot-step of each controller, in µs, over this bench's batches."""
    seconds: dict[str, float] = {}
    steps: dict[str, int] = {}
    for unit, result in zip(bench.units(), results, strict=True):
        seconds[unit.controller] = seconds.get(unit.controller, 0.0) + result.seconds
        steps[unit.controller] = steps.get(unit.controller, 0) + result.robot_steps
    return {c: 1e6 * seconds[c] / steps[c] for c in bench.controllers}


def run_bench(
    bench: Bench,
    out: Path,
    overwrite: bool,
    pool: Pool,
    throughput: bool,
    tick: Tick | None = None,
    writing: Callable[[int, int], None] | None = None,
    made: tuple[dict[str, Any], str] | None = None,
) -> list[dict[str, Any]]:
    """Run (or finish) `bench` in `pool` and write its outputs into `out`; returns the rows of
    results.csv. `tick(robot_steps)` reports the simulation, then `writing(done, total)` each
    output written (the throughput measurement, when asked for, counts as one). made: how the
    bench was made, the provenance block (provenance.py) for bench.json and report.html, and
    the effective configuration as TOML, written as config.toml.

    The caller has checked that `out` may be written (outdir.check_out_dir, which returns it
    resolved). `overwrite` allows replacing an earlier nnpid output folder there, and starting
    afresh when the store holds a bench with another manifest or is damaged (else StoreError).
    """
    with Store(out, bench.manifest(), overwrite) as store:
        results = execute(bench, store, pool, tick)
        rows = [row for result in results for row in result.rows]
        _write(bench, rows, results, store, out, overwrite, pool, throughput, writing, made)
        store.remove()
    return rows


def _write(bench: Bench, rows: list[dict[str, Any]], results: list[UnitResult], store: Store,
           out: Path, overwrite: bool, pool: Pool, throughput: bool,
           writing: Callable[[int, int], None] | None,
           made: tuple[dict[str, Any], str] | None) -> None:  # fmt: skip
    """results.csv, summary.md, the box plots, report.html and bench.json (and with `made`,
    config.toml), all at once into `out`; writing(done, total) after each."""
    total = 4 + len(bench.disturbances) + throughput
    done = 0

    def wrote() -> None:
        nonlocal done
        done += 1
        if writing is not None:
            writing(done, total)

    suite = bench.suite
    document: dict[str, Any] = {
        "suite": suite.name,
        "suite_version": suite.version,
        "jobs": pool.workers,
        "executor": pool.where,
        "cpu_count": os.cpu_count(),
        "per_step_us": per_step_us(bench, results),
    }
    notes = ""
    if made is not None:
        document["provenance"] = made[0]
        notes = provenance_markdown(made[0])
    header = {"suite": suite.name, "version": suite.version, "runs": bench.runs,
              "seed": bench.seed, "settle_threshold": suite.settle_threshold,
              "failure_threshold": suite.failure_threshold}  # fmt: skip
    if writing is not None:
        writing(0, total)
    if throughput:
        document["throughput"] = measure(bench.config)
        wrote()
    with staged(out, overwrite, "bench") as tmp:
        store.note_staging(tmp)
        write_results(rows, tmp / "results.csv")
        wrote()
        write_summary(rows, header, tmp / "summary.md")
        wrote()
        (tmp / "figures").mkdir()
        boxes = write_box_plots(rows, tmp / "figures", wrote)
        write_report(tmp / "summary.md", boxes, tmp / "report.html", notes)
        wrote()
        write_bench_json(document, tmp / "bench.json")
        if made is not None:
            (tmp / "config.toml").write_text(made[1])
        wrote()
