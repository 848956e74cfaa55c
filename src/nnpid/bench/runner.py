"""Run a bench: units of work over processes, each finished unit saved at once (resumable).

While a bench runs, finished units live in a hidden sibling of the output folder,
``.<out>.bench-partial/`` (manifest.json + units/<key>.json, each written to a temporary file and
renamed, so a kill never leaves half a unit). Started again with the same arguments, a bench
loads those units and computes only the others; with other arguments it refuses, naming the
folder. When every unit is done the outputs are written to a temporary sibling, moved into
place, and the partial folder is removed.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from dataclasses import asdict, dataclass
from hashlib import sha256
from importlib.metadata import version
from pathlib import Path
from typing import Any

import numpy as np

from nnpid.bench.report import write_bench_json, write_box_plots, write_results, write_summary
from nnpid.bench.scoring import score
from nnpid.bench.suite import Suite, Unit, batch_seed, reference, units
from nnpid.bench.throughput import measure
from nnpid.config import Config
from nnpid.experiment import make_controller
from nnpid.outdir import staged
from nnpid.plants.base import PlantFailure
from nnpid.sim import simulate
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
    config_text: str = ""  # the TOML the config came from, part of the manifest

    def manifest(self) -> dict[str, Any]:
        model = self.config.model  # a trained network (nn_pid_frozen) is identified by content
        extra = (
            {} if model is None else {"model_sha256": sha256(Path(model).read_bytes()).hexdigest()}
        )
        return {
            **extra,
            "nnpid": version("nnpid"),
            "suite": asdict(self.suite),
            "runs": self.runs,
            "seed": self.seed,
            "paths": {name: [list(p) for p in pts] for name, pts in self.paths.items()},
            "disturbances": list(self.disturbances),
            "controllers": list(self.controllers),
            "config": self.config_text,
            "plant": asdict(self.config.plant),
        }

    def references(self) -> dict[str, Reference]:
        """Each path's reference (ValueError for a path the timing law cannot drive)."""
        return {name: reference(self.config, np.array(pts), self.suite.laps)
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
    """Simulate one unit's batch and score each run; a failure is recorded, never raised."""
    config = bench.config
    controller = make_controller(unit.controller, config)
    plant = config.make_plant(unit.disturbance)
    seed = batch_seed(bench.seed, unit.path, unit.disturbance, unit.chunk)
    start = time.perf_counter()
    try:
        with np.errstate(all="ignore"):
            run = simulate(controller, plant, ref, robot=config.robot, n_robots=unit.count,
                           seed=seed)  # fmt: skip
        metrics, reasons = score(run, config.robot, bench.suite)
        for i, why in getattr(plant, "failures", {}).items():  # robots a batch plant stopped
            reasons[i] = why
    except (PlantFailure, ArithmeticError, np.linalg.LinAlgError, ValueError) as exc:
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


class Store:
    """The partial folder of a bench: its manifest and one JSON file per finished unit."""

    def __init__(self, out: Path, manifest: dict[str, Any]) -> None:
        self.root = _partial_root(out)
        self.units = self.root / "units"
        if _stored_matches(out, manifest) is False:
            raise ValueError(
                f"{self.root}: an unfinished bench with other arguments is there; rerun it "
                "with the same arguments to finish it, or delete that folder"
            )
        self.units.mkdir(parents=True, exist_ok=True)
        path = self.root / "manifest.json"
        if not path.exists():
            _write_atomic(path, json.dumps(manifest, indent=1))

    @staticmethod
    def unfinished(out: Path, manifest: dict[str, Any]) -> bool:
        """Whether `out` has a partial folder of a bench with exactly this manifest."""
        try:
            return _stored_matches(out, manifest) is True
        except ValueError:
            return False

    def load(self, key: str) -> UnitResult | None:
        path = self.units / f"{key}.json"
        if not path.exists():
            return None
        data = json.loads(path.read_text())
        return UnitResult(data["rows"], data["seconds"], data["robot_steps"])

    def save(self, key: str, result: UnitResult) -> None:
        _write_atomic(self.units / f"{key}.json", json.dumps(asdict(result)))

    def remove(self) -> None:
        shutil.rmtree(self.root)


def _partial_root(out: Path) -> Path:
    return out.parent / f".{out.name}.bench-partial"


def _stored_matches(out: Path, manifest: dict[str, Any]) -> bool | None:
    """Whether the partial folder of `out` was started with `manifest` (None: there is none).

    Raises ValueError if its manifest cannot be read.
    """
    path = _partial_root(out) / "manifest.json"
    if not path.exists():
        return None
    try:
        found = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"{path}: unreadable ({exc}); delete {path.parent} to restart") from None
    return bool(found == json.loads(json.dumps(manifest)))


def _write_atomic(path: Path, text: str) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(text)
    os.replace(tmp, path)


Tick = Callable[[int], None]


def execute(bench: Bench, store: Store, jobs: int, tick: Tick | None = None) -> list[UnitResult]:
    """Every unit's result in bench order: loaded from `store` if done, else computed and saved.

    tick(n) is called with the robot-steps of each unit as it finishes (loaded ones included).
    """
    refs = bench.references()
    todo = bench.units()
    results: dict[str, UnitResult] = {}
    pending = []
    for unit in todo:
        loaded = store.load(unit.key)
        if loaded is None:
            pending.append(unit)
        else:
            results[unit.key] = loaded
            if tick is not None:
                tick(loaded.robot_steps)
    for unit, result in _compute(bench, pending, refs, jobs):
        store.save(unit.key, result)
        results[unit.key] = result
        if tick is not None:
            tick(result.robot_steps)
    return [results[unit.key] for unit in todo]


def _compute(
    bench: Bench, pending: list[Unit], refs: dict[str, Reference], jobs: int
) -> Iterator[tuple[Unit, UnitResult]]:
    if jobs == 1:
        for unit in pending:
            yield unit, run_unit(bench, unit, refs[unit.path])
        return
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures: dict[Future[UnitResult], Unit] = {}
        queue = iter(pending)
        # Keep a few units per worker in flight: finished units are saved as they arrive.
        for unit in queue:
            futures[pool.submit(run_unit, bench, unit, refs[unit.path])] = unit
            if len(futures) >= 2 * jobs:
                break
        while futures:
            done, _ = wait(futures, return_when=FIRST_COMPLETED)
            for future in done:
                unit = futures.pop(future)
                yield unit, future.result()
                following = next(queue, None)
                if following is not None:
                    futures[pool.submit(run_unit, bench, following, refs[following.path])] = (
                        following
                    )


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
    jobs: int,
    throughput: bool,
    tick: Tick | None = None,
) -> list[dict[str, Any]]:
    """Run (or finish) `bench` and write its outputs into `out`; returns the rows of results.csv.

    The caller has checked that `out` may be written (outdir.check_out_dir, which returns it
    resolved); `overwrite` allows replacing an earlier nnpid output folder there.
    """
    store = Store(out, bench.manifest())
    results = execute(bench, store, jobs, tick)
    rows = [row for result in results for row in result.rows]
    suite = bench.suite
    document: dict[str, Any] = {
        "suite": suite.name,
        "suite_version": suite.version,
        "jobs": jobs,
        "cpu_count": os.cpu_count(),
        "per_step_us": per_step_us(bench, results),
    }
    if throughput:
        document["throughput"] = measure(bench.config)
    header = {"suite": suite.name, "version": suite.version, "runs": bench.runs,
              "seed": bench.seed, "settle_threshold": suite.settle_threshold,
              "failure_threshold": suite.failure_threshold}  # fmt: skip
    with staged(out, overwrite, "bench") as tmp:
        write_results(rows, tmp / "results.csv")
        write_summary(rows, header, tmp / "summary.md")
        (tmp / "figures").mkdir()
        write_box_plots(rows, tmp / "figures")
        write_bench_json(document, tmp / "bench.json")
    store.remove()
    return rows
