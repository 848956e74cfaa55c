"""The command line's subcommands as library calls: one function each, the arguments checked
before any work, then the work, the outputs and a summary on stdout (unless quiet).

``nnpid track --points p.csv --controller pid_tv --out out/`` is
``workflows.track(Path("out"), points=Path("p.csv"), controller="pid_tv")``. Bad input raises
:class:`~nnpid.failures.BadInput` before anything is written; a failed run or output raises
:class:`~nnpid.failures.RunFailed`, leaving nothing half-written (failures.py).
"""

from __future__ import annotations

import logging
import threading
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from contextlib import AbstractContextManager, contextmanager
from dataclasses import replace
from functools import partial, wraps
from pathlib import Path
from typing import TYPE_CHECKING, Literal, ParamSpec, TypeVar

import numpy as np
from tqdm import tqdm

from nnpid.baseline import BASELINE, with_baseline
from nnpid.config import Config, PlantConfig, load_config
from nnpid.controllers.registry import controller_names, model_controllers
from nnpid.experiment import Reproduction, robot_laps, run_experiment
from nnpid.failures import BadInput, RunFailed
from nnpid.learning.model import load_model
from nnpid.outdir import check_out_dir, resolve_out, staged
from nnpid.paper import is_paper_path
from nnpid.parallel import available_cores
from nnpid.plants.base import PlantFailure
from nnpid.provenance import config_toml, provenance
from nnpid.recording import Topics, check_target, read_path, read_recording, record_run
from nnpid.recording.recording import describe
from nnpid.report.outputs import write_outputs
from nnpid.sim import Diverged
from nnpid.trajectory.points import Waypoints, drop_stops
from nnpid.validation import one_line

if TYPE_CHECKING:
    import optuna

    from nnpid.tuning.study import Tuning

SUMMARY_KEYS = (
    ("max δ [mm]", "max_position_error_m", 1e3),
    ("RMS δ [mm]", "rms_position_error_m", 1e3),
    ("max|eθ| [mrad]", "max_heading_error_rad", 1e3),
    ("max|δV| [mm/s]", "max_linear_velocity_error_mps", 1e3),
    ("max|δΩ| [mrad/s]", "max_angular_velocity_error_radps", 1e3),
)  # milli-units in fixed point, as the report's tables
REDRAW_S = 0.5  # the longest a progress bar goes undrawn: its clock runs while its work is silent

P = ParamSpec("P")
R = TypeVar("R")


@contextmanager
def _input(where: str | None = None) -> Iterator[None]:
    """Input is validated here: a ValueError is bad input (its message prefixed by `where`)."""
    try:
        yield
    except BadInput:
        raise
    except ValueError as exc:
        message = one_line(exc)
        raise BadInput(f"{where}: {message}" if where else message) from None


def _failures(work: Callable[P, R]) -> Callable[P, R]:
    """A failed run or a dead worker process as RunFailed (nothing was written)."""

    @wraps(work)
    def reported(*args: P.args, **kwargs: P.kwargs) -> R:
        try:
            return work(*args, **kwargs)
        except (PlantFailure, Diverged) as exc:
            raise RunFailed(f"the run failed: {exc}") from exc
        except BrokenProcessPool:  # the OS killed a worker (out of memory?)
            raise RunFailed("a worker process died (killed by the system?); run the same command "
                            "again (a bench resumes)") from None  # fmt: skip

    return reported


@contextmanager
def _kept_alive(bar: tqdm) -> Iterator[tqdm]:
    """`bar` redrawn every REDRAW_S while the block runs, so that progress never goes silent
    for long on a piece of work that does not report (writing a report, an animation)."""
    stop = threading.Event()

    def redraw() -> None:
        while not stop.wait(REDRAW_S):
            bar.refresh()

    thread = threading.Thread(target=redraw, name="nnpid-progress", daemon=True)
    thread.start()
    try:
        yield bar
    finally:
        stop.set()
        thread.join()


def _writing(bar: tqdm, done: int, total: int) -> None:
    """The bench's bar, once its simulation is done, counting the outputs written."""
    if bar.disable:
        return
    if bar.desc != "writing":  # its clock keeps the bench's time: simulation and writing
        bar.set_description_str("writing", refresh=False)
        bar.unit, bar.unit_scale = "file", False
        started = bar.start_t
        bar.reset(total=total)
        bar.start_t = started
    bar.update(done - bar.n)


class _Progress:
    """One progress bar per named piece of work on stderr (when it is a terminal), kept alive."""

    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.bar: tqdm | None = None
        self.alive: AbstractContextManager[tqdm] | None = None
        self.name = ""

    def __enter__(self) -> _Progress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __call__(self, name: str, done: float, total: int) -> None:
        """`done` of `total` pieces of work called `name` (a float: parts count by fraction)."""
        if not self.enabled:
            return
        if name != self.name:
            self.close()
            self.name = name
            self.bar = tqdm(
                total=total, desc=f"{name:<13}", leave=False, disable=None,
                bar_format="{desc} {percentage:3.0f}%|{bar}| {elapsed}<{remaining}",
            )  # fmt: skip
            self.alive = _kept_alive(self.bar)
            self.alive.__enter__()
        if self.bar is not None:
            if self.bar.total != total:  # a bar started before its work knew its size
                self.bar.total = total
            self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.alive is not None:
            self.alive.__exit__(None, None, None)
            self.alive = None
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def summary(repro: Reproduction, paper: bool = True) -> str:
    """The table of the runs' errors, the path and the plant, as `reproduce` prints it; `paper`:
    with the paper's sample count beside the path's (only for the paper's path)."""
    from nnpid.paper import N_POINTS
    from nnpid.report.tables import fixed

    head = f"{'run':<28}" + "".join(f"{label:>17}" for label, _, _ in SUMMARY_KEYS)
    rows = [head, "-" * len(head)]
    for name, ev in repro.evaluations.items():
        values = ev.metrics.as_dict()
        cells = (fixed(values[key] * f) for _, key, f in SUMMARY_KEYS)
        rows.append(f"{name:<28}" + "".join(f"{cell:>17}" for cell in cells))
    ref = repro.reference
    versus = f" (paper: {N_POINTS})" if paper else ""
    rows.append(
        f"path: {ref.n_samples} samples per lap{versus}, {ref.length:.3f} m, {ref.duration:.1f} s"
    )
    speed = ", ".join(f"{n} {repro.real_time_factor(n):.0f}×" for n in repro.wall_s)
    rows.append(f"plant: {repro.plant.label}; simulated/wall-clock time: {speed}")
    return "\n".join(rows)


def configure(
    config: Path | None = None,
    seed: int | None = None,
    plant: Literal["kinematic", "mujoco"] | None = None,
    scenario: str | None = None,
    odometry: bool = False,
    model: Path | None = None,
) -> Config:
    """The `config` file with the command line's overrides (seed, plant, scenario, odometry,
    model), checked: a bad model file or plant fails here, before any work (BadInput)."""
    with _input():
        cfg = load_config(config)
        if seed is not None:
            cfg = replace(cfg, seed=seed)
        kind = cfg.plant
        if plant is not None:
            same = kind.scenario if plant == kind.kind else "nominal"
            kind = replace(kind, kind=plant, scenario=same)
        if scenario is not None:
            kind = replace(kind, scenario=scenario)
        if odometry:
            kind = replace(kind, odometry=True)
        if model is not None:
            load_model(model)  # a bad model file fails here, before any work
            cfg = replace(cfg, model=str(model.resolve()))
    where = f"{config} or --plant/--scenario" if config else "--plant/--scenario"
    with _input(where):
        cfg = replace(cfg, plant=kind)
        cfg.make_plant()  # an unknown scenario or bad [physics] fails here, before any work
    return cfg


def _names(option: str, text: str | None, valid: Sequence[str]) -> tuple[str, ...]:
    """A comma list of names checked against `valid` (None: all of them); an empty or repeated
    entry is refused, not dropped."""
    if text is None:
        return tuple(valid)
    names = tuple(n.strip() for n in text.split(","))
    if not all(names):
        raise BadInput(f"{option}: empty name in {text!r} (a comma list of {', '.join(valid)})")
    repeated = [n for i, n in enumerate(names) if n in names[:i]]
    if repeated:
        raise BadInput(f"{option}: {', '.join(dict.fromkeys(repeated))} named twice in {text!r}")
    unknown = [n for n in names if n not in valid]
    if unknown:
        raise BadInput(f"{option}: unknown {', '.join(unknown)} (one of {', '.join(valid)})")
    return names


def _bench_controllers(text: str | None, suite: Sequence[str], config: Config) -> tuple[str, ...]:
    """--controllers of a bench: the suite's, and with --model those that need a trained model
    (without it, naming one is refused as it is by nnpid track: it needs --model); then
    feedforward, the baseline every bench runs, unless named (baseline.with_baseline)."""
    valid = (*suite, *model_controllers())
    if text is None:
        return with_baseline(valid if config.model else tuple(suite))
    names = _names("--controllers", text, valid)
    needing = [n for n in names if n in model_controllers()]
    if needing and config.model is None:
        raise BadInput(f"--controllers: {needing[0]} needs a trained model (--model FILE from "
                       "nnpid train)")  # fmt: skip
    return with_baseline(names)


def reproduce(
    out: Path,
    *,
    config: Path | None = None,
    seed: int | None = None,
    overwrite: bool = False,
    quiet: bool = False,
    plant: Literal["kinematic", "mujoco"] | None = None,
    odometry: bool = False,
    model: Path | None = None,
    scenario: str | None = None,
    animate: bool = False,
    record: Path | None = None,
    jobs: int | None = None,
    argv: Sequence[str] = (),
) -> Reproduction:
    """`nnpid reproduce`: the paper's experiment with every registered controller into `out`
    (`jobs` worker processes, default: every core)."""
    cfg = configure(config, seed, plant, scenario, odometry, model)
    controllers = controller_names(with_model=bool(cfg.model))
    return _experiment("reproduce", out, cfg, controllers, None, config or "path",
                       overwrite, quiet, animate, record, jobs, argv)  # fmt: skip


def track(
    out: Path,
    *,
    points: Path,
    controller: str,
    path_topic: str | None = None,
    config: Path | None = None,
    seed: int | None = None,
    overwrite: bool = False,
    quiet: bool = False,
    plant: Literal["kinematic", "mujoco"] | None = None,
    odometry: bool = False,
    model: Path | None = None,
    scenario: str | None = None,
    animate: bool = False,
    record: Path | None = None,
    jobs: int | None = None,
    argv: Sequence[str] = (),
) -> Reproduction:
    """`nnpid track`: the path of the file `points` with the controllers of the comma list
    `controller` into `out`, and feedforward alone beside them (run_experiment's baseline;
    --record and --animate take the named controllers' runs only)."""
    cfg = configure(config, seed, plant, scenario, odometry, model)
    with _input():
        cfg, waypoints = cfg.with_waypoints(read_path(points, path_topic), str(points))
    names = _names("--controller", controller, controller_names(with_model=True))
    return _experiment("track", out, cfg, names, waypoints, points, overwrite, quiet, animate,
                       record, jobs, argv)  # fmt: skip


@_failures
def _experiment(
    command: str,
    out: Path,
    config: Config,
    controllers: tuple[str, ...],
    points: np.ndarray | None,
    source: object,
    overwrite: bool,
    quiet: bool,
    animate: bool,
    record: Path | None,
    jobs: int | None,
    argv: Sequence[str],
) -> Reproduction:
    jobs = available_cores() if jobs is None else jobs
    with _input():
        if record is not None:
            check_target(record)
        resolved = check_out_dir(out, overwrite)
        curve = config.curve(points if points is not None else config.points(), warn=True)
    work = robot_laps(config, controllers)
    if config.plant != PlantConfig():  # the same experiment on the ideal plant too
        work += robot_laps(replace(config, plant=PlantConfig()), controllers, False)
    # timing errors and the work budget surface here, before any simulation
    with _input(str(source)):
        runs = len(with_baseline(controllers))  # the feedforward baseline runs too
        config.reference(curve, work, f"laps = {config.laps}, {runs} controllers")
    # An unwritable --out fails now, when the staging folder is made.
    with _Progress(not quiet) as progress, staged(resolved, overwrite, command) as tmp:
        progress("simulating", 0, 1)  # the bar runs while the controllers are set up
        # A diverging controller is reported by Diverged in one line, not by numpy's warnings.
        with np.errstate(over="ignore", invalid="ignore"):
            repro = run_experiment(config, controllers, points, progress, jobs=jobs)
            baseline = None
            if config.plant != PlantConfig():
                ideal = replace(config, plant=PlantConfig())
                baseline = run_experiment(
                    ideal, controllers, points, discriminating=False, jobs=jobs
                )
        progress("writing", 0, 1)  # and while metrics.json and the tables are written
        write_outputs(repro, tmp, baseline, jobs, partial(progress, "writing"),
                      provenance(config, list(argv)), config_toml(config),
                      paper=True if command == "reproduce" else None,
                      animate_robot=config.robot if animate else None,
                      animated=None if command == "reproduce" else controllers)  # fmt: skip
        progress.close()
        # --record: the first controller other than the baseline (reproduce's list starts with
        # it), the baseline itself when it is the only one
        recorded = next((c for c in controllers if c != BASELINE), controllers[0])
        if record is not None:
            record_run(record, repro.runs[recorded], config.robot)
    if not quiet:
        paper = command == "reproduce" or (points is not None and is_paper_path(points))
        print(summary(repro, paper))
        print(f"wrote {out}/ (report.html, metrics.json, figures, CSVs)")
        if record is not None:
            print(f"wrote {record} (the run of {recorded}, docs/recording.md)")
    return repro


@_failures
def bench(
    out: Path,
    *,
    config: Path | None = None,
    seed: int | None = None,
    overwrite: bool = False,
    quiet: bool = False,
    plant: Literal["kinematic", "mujoco"] | None = None,
    odometry: bool = False,
    model: Path | None = None,
    suite: str = "standard",
    runs: int | None = None,
    controllers: str | None = None,
    paths: str | None = None,
    disturbances: str | None = None,
    points: Sequence[Path] | None = None,
    record: Path | None = None,
    path_topic: str | None = None,
    jobs: int | None = None,
    throughput: bool = False,
    no_throughput: bool = False,
    executor: str = "local",
    address: str | None = None,
    argv: Sequence[str] = (),
) -> list[dict[str, object]]:
    """`nnpid bench`: the comma lists of `controllers`, `paths` and `disturbances` of `suite`
    (default: all), `runs` seeded runs per cell, into `out`; returns the rows of results.csv.
    The units run on `executor` (executors.py: "local", `jobs` processes, default 1; "dask", a
    local cluster of `jobs` processes, default every core, or the scheduler at `address`).
    throughput: also measure the engine's throughput (no_throughput, the default, is kept for
    old command lines). argv: the command line, for the provenance of bench.json and
    report.html."""
    from nnpid.bench.runner import Bench, first_run, run_bench  # only the bench needs these
    from nnpid.bench.store import unfinished
    from nnpid.bench.suite import SUITES
    from nnpid.budget import over_budget
    from nnpid.executors import open_pool
    from nnpid.trajectory.paths import path_points

    cfg = configure(config, seed, plant, None, odometry, model)
    chosen = SUITES[suite]
    for option, value in (("--runs", runs), ("--jobs", jobs)):
        if value is not None and value < 1:
            raise BadInput(f"{option} must be >= 1, got {value}")
    named = {n: tuple(map(tuple, path_points(n))) for n in _names("--paths", paths, chosen.paths)}
    for file in points or ():
        if file.stem in named or file.stem in chosen.paths:
            raise BadInput(f"{file}: path name {file.stem!r} is taken; rename the file")
        with _input():
            waypoints = read_path(file, path_topic)
        if waypoints.times is not None:
            logging.getLogger("nnpid").warning(
                "note: %s: bench times every path by [timing]; the recorded times are not used",
                file,
            )
            waypoints = Waypoints(drop_stops(waypoints.points))
        with _input():
            _, xy = cfg.with_waypoints(waypoints, str(file))
        named[file.stem] = tuple(map(tuple, xy))
    # The disturbance axis: the suite's kinematic disturbances, or MuJoCo's physics scenarios.
    scenarios = chosen.disturbances if cfg.plant.kind == "kinematic" else cfg.scenarios()
    work = Bench(
        suite=chosen,
        runs=runs or chosen.runs,
        seed=cfg.seed,
        paths=named,
        disturbances=_names("--disturbances", disturbances, scenarios),
        controllers=_bench_controllers(controllers, chosen.controllers, cfg),
        config=cfg,
    )
    with _input():
        # A bench killed after its outputs were moved into place finishes on the same command.
        overwrite = overwrite or unfinished(resolve_out(out), work.manifest())
        if record is not None:
            check_target(record)
        resolved = check_out_dir(out, overwrite)
        refs = work.references()  # timing errors surface here, before any simulation
    total = sum(u.count * refs[u.path].n_samples for u in work.units())
    if total > cfg.budget:
        cells = len(work.paths) * len(work.disturbances) * len(work.controllers)
        raise over_budget(
            total, cfg.budget, f"bench --runs {work.runs} × {cells} cells", kept=False
        )
    # An unreachable scheduler fails here, before the store is made.
    with open_pool(executor, jobs, address) as pool, tqdm(
        total=total, unit="robot-step", unit_scale=True, desc="bench",
        disable=True if quiet else None,
    ) as bar, _kept_alive(bar):  # fmt: skip
        made = provenance(cfg, list(argv)), config_toml(cfg)
        rows = run_bench(work, resolved, overwrite, pool, throughput, bar.update,
                         partial(_writing, bar), made)  # fmt: skip
    if record is not None:
        with np.errstate(all="ignore"):
            record_run(record, first_run(work), cfg.robot)
    if not quiet:
        failures = sum(row["failed"] for row in rows)
        baseline = sum(row["failed"] for row in rows if row["controller"] == BASELINE)
        of = f" ({baseline} of them {BASELINE}'s, the baseline)" if baseline else ""
        print(f"{len(rows)} runs, {failures} failed{of}; wrote {out}/ (report.html, summary.md, "
              "results.csv, bench.json, config.toml, figures)")  # fmt: skip
        if record is not None:
            first = rows[0]
            print(f"wrote {record} (the run {first['scenario']} {first['controller']} seed "
                  f"{first['seed']}, docs/recording.md)")  # fmt: skip
    return rows


@_failures
def train(
    out: Path,
    *,
    config: Path | None = None,
    seed: int | None = None,
    overwrite: bool = False,
    quiet: bool = False,
    recordings: Sequence[Path] | None = None,
    topic: Sequence[str] = (),
) -> Path:
    """`nnpid train`: the stand-alone network, on simulations of the PID-TV or only on the
    `recordings`, written as `out`/model.json with its report; returns model.json's path."""
    from nnpid.learning.report import write_report as write_training_report
    from nnpid.learning.train import train as train_model
    from nnpid.recording.pairs import recorded_pairs

    with _input():
        cfg = load_config(config)
        recorded = None
        if recordings:  # every recording is read and checked before any work
            topics = Topics.parse(list(topic))
            recorded = recorded_pairs([read_recording(f, topics) for f in recordings],
                                      cfg.pid_tv)  # fmt: skip
        resolved = check_out_dir(out, overwrite)
    # An unwritable --out fails now, when the staging folder is made.
    with _Progress(not quiet) as progress, staged(resolved, overwrite, "train") as tmp:
        model, history, valid = train_model(cfg, seed, recorded, progress)
        model.save(tmp / "model.json")
        write_training_report(model, history, valid, tmp / "report.html")
    if not quiet:
        r2 = ", ".join(f"{v:.4f}" for v in model.info["validation"]["r2"])
        print(f"held-out R² (u_1, u_2): {r2}; {history.seconds:.1f} s")
        print(f"wrote {out}/ (model.json, report.html)")
    return out / "model.json"


def doctor(*, warm: bool = False) -> None:
    """`nnpid doctor`: where the compiled engine is cached and whether it is warm (`warm`:
    compile it now)."""
    from nnpid.engine import cache_status
    from nnpid.engine import warm as compile_engine

    if warm:  # a cold cache compiles for about a minute: the bar keeps counting meanwhile
        with _Progress(True) as progress:
            progress("compiling", 0, 2)
            status = compile_engine(partial(progress, "compiling"))
    else:
        status = cache_status()
    print(f"engine cache: {status.path}")
    for name, ready in status.warm.items():
        print(
            f"  {name}: {'warm' if ready else 'cold: compiles on first use (nnpid doctor --warm)'}"
        )


def recording(file: Path, *, topic: Sequence[str] = ()) -> str:
    """`nnpid recording`: a recording (CSV, MCAP, bag) read, checked and summarised on stdout."""
    with _input():
        text = f"{file}: {describe(read_recording(file, Topics.parse(list(topic))))}"
    print(text)
    return text


@_failures
def export(
    model: Path,
    format: str,
    out: Path,
    *,
    precision: str = "double",
    config: Path | None = None,
    overwrite: bool = False,
    quiet: bool = False,
) -> list[str]:
    """`nnpid export`: the model file `model` as `format` (json, onnx, c) into `out`; returns the
    names of the files written."""
    from nnpid.export.files import write_export

    with _input():
        cfg = load_config(config)
        trained = load_model(model)
        resolved = check_out_dir(out, overwrite)
    with staged(resolved, overwrite, "export") as tmp:
        names = [p.name for p in write_export(trained, format, tmp, cfg.timing.dt,
                                              cfg.robot, precision)]  # fmt: skip
    if not quiet:
        print(f"wrote {out}/ ({', '.join(names)}; docs/deploy.md)")
    return names


@_failures
def tune(
    out: Path,
    *,
    controller: str,
    trials: int,
    storage: str | None = None,
    study: str | None = None,
    paths: str | None = "paper",
    disturbances: str | None = "combined",
    runs: int = 30,
    batch: int = 4,
    executor: str = "local",
    address: str | None = None,
    jobs: int | None = None,
    seed: int | None = None,
    sampler_seed: int | None = None,
    config: Path | None = None,
    overwrite: bool = False,
    quiet: bool = False,
) -> Path:
    """`nnpid tune`: `controller`'s gains tuned by optuna until the study has `trials` trials,
    each a bench of the comma lists `paths` × `disturbances`, `runs` runs per cell (bench seed
    `seed`), `batch` trials at a time on `executor`; the study in `storage` (default:
    `out`/study.db) under the name `study` (default: the controller's) goes on if it exists. The
    sampler's seed is `sampler_seed` (default: the bench seed). Writes best.toml (a fragment
    --config reads), trials.csv, history.png and report.html into `out`; returns best.toml's
    path (docs/tuning.md)."""
    try:
        import optuna  # noqa: F401
        import sqlalchemy  # noqa: F401
    except ImportError as exc:
        raise BadInput(
            f"nnpid tune needs the tune extra: pip install 'nnpid[tune]' ({exc})"
        ) from None
    from nnpid.bench.runner import Bench
    from nnpid.bench.suite import SUITES
    from nnpid.executors import open_pool
    from nnpid.trajectory.paths import path_points
    from nnpid.tuning import folder
    from nnpid.tuning.space import defaults, space
    from nnpid.tuning.study import Tuning, finished, open_study, run_trials

    for option, value in (("--trials", trials), ("--runs", runs), ("--batch", batch),
                          ("--jobs", jobs)):  # fmt: skip
        if value is not None and value < 1:
            raise BadInput(f"{option} must be >= 1, got {value}")
    if sampler_seed is not None and sampler_seed < 0:
        raise BadInput(f"--sampler-seed must be >= 0, got {sampler_seed}")
    params = space(controller)
    cfg = configure(config, seed)
    chosen = SUITES["standard"]
    named = {n: tuple(map(tuple, path_points(n))) for n in _names("--paths", paths, chosen.paths)}
    bench = Bench(suite=chosen, runs=runs, seed=cfg.seed, paths=named,
                  disturbances=_names("--disturbances", disturbances, chosen.disturbances),
                  controllers=(controller,), config=cfg)  # fmt: skip
    work = Tuning(bench, params)
    with _input(str(config) if config else None):
        defaults(params, cfg)  # a tuned key switched off in --config
    with _input():
        resolved = folder.check_folder(out, overwrite)
        bench.references()  # timing errors and the work budget, before any work
    name, seeded = study or controller, cfg.seed if sampler_seed is None else sampler_seed
    url = storage or f"sqlite:///{resolved / folder.STUDY}"
    if storage is not None:  # a storage that cannot be used fails before the folder is made
        open_study(work, url, name, seeded)
    with open_pool(executor, jobs, address) as pool:
        folder.prepare(resolved, overwrite)
        found = open_study(work, url, name, seeded)
        done = len(finished(found))
        with tqdm(total=max(trials, done), initial=done, unit="trial", desc="tune",
                  disable=True if quiet else None) as bar, _kept_alive(bar):  # fmt: skip
            run_trials(work, found, trials, pool, batch, lambda _: bar.update(1))
    line = _tune_outputs(work, found, resolved)
    if not quiet:
        print(f"tune {controller}: {line}; wrote {out}/ (best.toml, report.html, trials.csv)")
    return out / "best.toml"


def _tune_outputs(work: Tuning, found: optuna.Study, where: Path) -> str:
    """best.toml (if a trial had no failure), trials.csv, history.png and report.html, each
    written at once; returns the summary line."""
    from nnpid.tuning import folder
    from nnpid.tuning import report as write
    from nnpid.tuning.study import baseline, best, finished

    trials, top, default = finished(found), best(found), baseline(found)
    bench = work.bench
    cells = [f"{p}/{d}" for p in bench.paths for d in bench.disturbances]
    lines = write.summary(work.controller, top, default, len(trials), cells, bench.runs,
                          bench.seed)  # fmt: skip
    figure = where / "history.png"
    folder.replace_file(
        figure, lambda tmp: write.write_history(trials, default.value if default else None, tmp)
    )
    folder.replace_file(where / "trials.csv",
                        lambda tmp: write.write_trials(trials, work.params, tmp))  # fmt: skip
    folder.replace_file(
        where / "report.html",
        lambda tmp: write.write_report(lines, top, default, work.params, figure, tmp),
    )
    if top is not None:
        header = f"nnpid tune --controller {work.controller}: {lines[-1]}\non {lines[2]}"
        folder.replace_file(
            where / "best.toml", lambda tmp: write.write_best(top, work.params, header, tmp)
        )
    return lines[-1]
