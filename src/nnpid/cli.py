"""Command line: arguments -> config -> library calls -> files. No logic lives here."""

from __future__ import annotations

import argparse
import logging
import sys
from collections.abc import Callable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import replace
from functools import partial
from importlib.metadata import version
from pathlib import Path

import numpy as np
from tqdm import tqdm

from nnpid.bench.runner import Bench, first_run, run_bench
from nnpid.bench.store import StoreError, unfinished
from nnpid.bench.suite import SUITES
from nnpid.budget import over_budget
from nnpid.config import Config, PlantConfig, load_config
from nnpid.controllers.registry import controller_names, model_controllers
from nnpid.experiment import Reproduction, robot_laps, run_experiment
from nnpid.export.files import FORMATS, PRECISIONS, write_export
from nnpid.interrupts import Terminated, exit_status, signals_as_exceptions
from nnpid.learning.model import load_model
from nnpid.learning.report import write_report as write_training_report
from nnpid.learning.train import train
from nnpid.outdir import OutputError, check_out_dir, resolve_out, staged
from nnpid.parallel import available_cores
from nnpid.plants.base import PlantFailure
from nnpid.plants.disturbances import DISTURBANCES
from nnpid.provenance import config_toml, provenance
from nnpid.recording import Topics, check_target, read_path, read_recording, record_run
from nnpid.recording.pairs import recorded_pairs
from nnpid.recording.recording import describe
from nnpid.report.outputs import write_outputs
from nnpid.sim import Diverged
from nnpid.trajectory.paths import path_points
from nnpid.trajectory.points import Waypoints, drop_stops

SUMMARY_KEYS = (
    ("max δ [mm]", "max_position_error_m", 1e3),
    ("RMS δ [mm]", "rms_position_error_m", 1e3),
    ("max|eθ| [rad]", "max_heading_error_rad", 1.0),
    ("max|δV| [m/s]", "max_linear_velocity_error_mps", 1.0),
    ("max|δΩ| [rad/s]", "max_angular_velocity_error_radps", 1.0),
)


DESCRIPTION = """\
Trajectory tracking for differential-drive robots: the paper's NN-PID (a perceptron trained
online to imitate a time-varying PID), its teacher PID-TV, Kanayama, Nav2's Regulated Pure
Pursuit and an LTV-MPC, on the paper's path or yours, with ROS 2 data in and out.
Run 'nnpid COMMAND --help' for a command's options and an example; docs/ explains each part."""

# The physics scenarios of plants/mujoco.py (PHYSICS_SCENARIOS), named here so that the help
# does not import MuJoCo (tests/test_cli.py checks the two agree).
PHYSICS_SCENARIO_NAMES = ("nominal", "payload", "low_friction", "force_limit")

EXAMPLES = {
    "reproduce": "example:\n  nnpid reproduce --out repro/ --seed 0\n"
    "  nnpid reproduce --out repro_hard/ --scenario combined --record run.mcap",
    "track": "example:\n"
    "  nnpid track --points my_path.csv --controller pid_tv,nn_pid --out track/\n"
    "  nnpid track --points run.mcap --path-topic /odom --controller rpp --out again/",
    "bench": "example:\n  nnpid bench --out bench/ --runs 5 --paths paper,circle --controllers "
    "pid_tv,rpp,mpc\n  nnpid bench --out bench_mine/ --points my_path.csv --paths circle "
    "--record first.mcap",
    "train": "example:\n  nnpid train --out model/ --seed 0\n"
    "  nnpid train --from rec0.mcap --from rec1.mcap --out model_rec/",
    "recording": "example:\n  nnpid recording run.mcap\n"
    "  nnpid recording robot.db3 --topic odom=/robot/odom --topic cmd_vel=/robot/cmd_vel",
    "doctor": "example:\n  nnpid doctor\n  nnpid doctor --warm",
    "export": "example:\n  nnpid export --model model/model.json --format c --out c/\n"
    "  nnpid export --model model/model.json --format onnx --precision single --out onnx/",
}


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # type: ignore[override]
        """One line, exit status 2 (argparse would print the whole usage first)."""
        self.exit(2, f"error: {message} (see 'nnpid --help')\n")


def _at_least(minimum: int) -> Callable[[str], int]:
    """An argparse type: an integer >= minimum (--seed: numpy's generators take no negative
    seed; --jobs: at least one process)."""

    def integer(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {value}")
        return value

    return integer


def _parser() -> argparse.ArgumentParser:
    frozen = ", ".join(model_controllers())  # controllers that need --model
    parser = _Parser(prog="nnpid", description=DESCRIPTION,
                     formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    parser.add_argument("--version", action="version", version=f"nnpid {version('nnpid')}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    def command(name: str, text: str, parents: list[_Parser]) -> _Parser:
        made: _Parser = sub.add_parser(
            name, parents=parents, help=text, description=text, epilog=EXAMPLES[name],
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )  # fmt: skip
        return made

    common = _Parser(add_help=False)
    common.add_argument("--out", type=Path, required=True, help="output folder (created)")
    common.add_argument("--config", type=Path, help="TOML file; defaults are the paper's")
    common.add_argument("--seed", type=_at_least(0), help="seed of the network initialisation")
    common.add_argument(
        "--overwrite", action="store_true", help="replace an earlier nnpid output folder --out"
    )
    common.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    common.add_argument(
        "--plant", choices=("kinematic", "mujoco"), help="plant kind (default: [plant] kind)"
    )
    common.add_argument(
        "--odometry", action="store_true", help="mujoco: pose from the wheel encoders"
    )
    common.add_argument(
        "--model",
        type=Path,
        help=f"model.json of nnpid train: adds the controller {frozen}",
    )
    single = _Parser(add_help=False)  # one plant scenario: reproduce and track
    single.add_argument(
        "--scenario", metavar="NAME",
        help=f"the disturbance of the kinematic plant: {', '.join(DISTURBANCES)}; or the mujoco "
        f"plant's physics scenario: {', '.join(PHYSICS_SCENARIO_NAMES)} (default: [plant] "
        "scenario, nominal)",
    )  # fmt: skip
    reproduce = command("reproduce", "the paper's experiment, figures and table",
                        [common, single])  # fmt: skip
    track = command("track", "track any path with any controller", [common, single])
    track.add_argument(
        "--points", type=Path, required=True, metavar="FILE",
        help="the path: CSV with x,y (or pose.position.x,pose.position.y) columns in metres and "
        "an optional t column in s (a timed path), or a bag/MCAP (docs/recording.md)",
    )  # fmt: skip
    track.add_argument(
        "--controller", required=True, metavar="NAMES",
        help=f"one of {', '.join(controller_names())} ({frozen} with --model), or a comma list",
    )  # fmt: skip
    for subcommand in (reproduce, track):
        subcommand.add_argument(
            "--animate", action="store_true", help="also write a top-view animation of each run"
        )
        subcommand.add_argument(
            "--record", type=Path, metavar="FILE",
            help="also write the first controller's run as FILE.mcap (ROS 2) or FILE.csv",
        )  # fmt: skip
        subcommand.add_argument(
            "--jobs", type=_at_least(1), default=available_cores(),
            help="worker processes for the runs and figures (default: the cores, %(default)s)",
        )  # fmt: skip
    training = command("train", "train the stand-alone network on the PID-TV", [])
    training.add_argument("--out", type=Path, required=True, help="output folder (created)")
    training.add_argument("--config", type=Path, help="TOML file; [train] sets the training")
    training.add_argument("--seed", type=_at_least(0), help="seed of the data set and the training")
    training.add_argument("--overwrite", action="store_true", help="replace a non-empty --out")
    training.add_argument("--quiet", action="store_true", help="no summary")
    training.add_argument(
        "--from", dest="recordings", type=Path, action="append", metavar="RECORDING",
        help="learn only from this recording (repeatable; docs/recording.md), not simulations",
    )  # fmt: skip
    recording = command("recording", "check a recording (CSV, MCAP, bag) and summarise it", [])
    recording.add_argument("file", type=Path, help="FILE.csv, FILE.mcap, FILE.db3 or a bag folder")
    for subcommand in (training, recording):
        subcommand.add_argument(
            "--topic", action="append", default=[], metavar="KEY=/NAME",
            help="ROS 2 topic of a recording, KEY one of odom, cmd_vel, plan, desired_pose, "
            "desired_twist; e.g. odom=/robot/odom (docs/recording.md)",
        )  # fmt: skip
    export = command("export", "write a trained model as JSON, ONNX or C99 (docs/deploy.md)", [])
    export.add_argument("--model", type=Path, required=True, help="model.json of nnpid train")
    export.add_argument("--format", required=True, choices=FORMATS, help="what to write")
    export.add_argument("--out", type=Path, required=True, help="output folder (created)")
    export.add_argument(
        "--precision", choices=tuple(PRECISIONS), default="double",
        help="number type of the ONNX graph / the C code (default: double)",
    )  # fmt: skip
    export.add_argument(
        "--config", type=Path, help="TOML file: [timing] dt and [robot] (wheel limit) for C"
    )
    export.add_argument("--overwrite", action="store_true", help="replace an earlier export")
    export.add_argument("--quiet", action="store_true", help="no summary")
    bench = command("bench", "compare controllers over a suite of paths and disturbances",
                    [common])  # fmt: skip
    bench.set_defaults(scenario=None)  # every scenario of the suite: choose with --disturbances
    standard = SUITES["standard"]
    bench.add_argument(
        "--suite",
        default="standard",
        choices=tuple(SUITES),
        help="scenario suite (default: standard)",
    )
    bench.add_argument("--runs", type=int, help="seeded runs per cell (default: the suite's)")
    bench.add_argument(
        "--controllers", metavar="NAMES",
        help=f"comma list of {', '.join(standard.controllers)} ({frozen} with --model; "
        "default: all)",
    )  # fmt: skip
    bench.add_argument(
        "--paths", metavar="NAMES",
        help=f"comma list of {', '.join(standard.paths)} (default: all)",
    )  # fmt: skip
    bench.add_argument(
        "--disturbances", metavar="NAMES",
        help=f"comma list of {', '.join(standard.disturbances)}; with --plant mujoco, of "
        f"{', '.join(PHYSICS_SCENARIO_NAMES)} (default: all)",
    )  # fmt: skip
    bench.add_argument(
        "--points", type=Path, action="append", metavar="FILE",
        help="extra path, named by the file: CSV with x,y columns or a bag/MCAP (repeatable)",
    )  # fmt: skip
    bench.add_argument(
        "--record", type=Path, metavar="FILE",
        help="also write the first run of results.csv (the first of --paths, --disturbances and "
        "--controllers, seed 0) as FILE.mcap (ROS 2) or FILE.csv",
    )  # fmt: skip
    for subcommand in (track, bench):
        subcommand.add_argument(
            "--path-topic", metavar="/NAME",
            help="--points of a bag: the nav_msgs/Path, Odometry or PoseStamped topic "
            "(default: /plan, else /odom)",
        )  # fmt: skip
    bench.add_argument("--jobs", type=int, help="worker processes (default: 1)")
    bench.add_argument(
        "--throughput", action="store_true",
        help="also measure the engine's throughput into bench.json (about 10 s more)",
    )  # fmt: skip
    bench.add_argument("--no-throughput", action="store_true", help=argparse.SUPPRESS)  # default
    doctor = command("doctor", "where the compiled engine is cached and whether it is warm", [])
    doctor.add_argument("--warm", action="store_true", help="compile the engine now, once")
    return parser


class _Progress:
    def __init__(self, enabled: bool) -> None:
        self.enabled = enabled
        self.bar: tqdm | None = None
        self.name = ""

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
        if self.bar is not None:
            self.bar.update(done - self.bar.n)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
            self.bar = None


def _summary(repro: Reproduction) -> str:
    head = f"{'run':<24}" + "".join(f"{label:>17}" for label, _, _ in SUMMARY_KEYS)
    rows = [head, "-" * len(head)]
    for name, ev in repro.evaluations.items():
        values = ev.metrics.as_dict()
        rows.append(
            f"{name:<24}" + "".join(f"{values[key] * f:>17.4g}" for _, key, f in SUMMARY_KEYS)
        )
    ref = repro.reference
    rows.append(
        f"path: {ref.n_samples} samples per lap (paper: 892), {ref.length:.3f} m, "
        f"{ref.duration:.1f} s"
    )
    speed = ", ".join(f"{n} {repro.real_time_factor(n):.0f}×" for n in repro.wall_s)
    rows.append(f"plant: {repro.plant.label}; simulated/wall-clock time: {speed}")
    return "\n".join(rows)


def main(argv: Sequence[str] | None = None) -> int:
    with signals_as_exceptions():
        command = None
        try:  # a signal while the arguments are parsed is an interrupt too
            args = _parser().parse_args(argv)
            args.argv = list(sys.argv[1:] if argv is None else argv)  # for the provenance
            command = args.command
            _notices(getattr(args, "quiet", False))  # not every subcommand has --quiet
            return _run(args)
        except (KeyboardInterrupt, Terminated) as exc:
            hint = ": run the same command again to resume" if command == "bench" else ""
            print(f"interrupted{hint}", file=sys.stderr)
            return exit_status(exc)


def _doctor(warm: bool) -> int:
    """Where the compiled engine is cached and whether it is warm (--warm: compile it now)."""
    from nnpid.engine import cache_status
    from nnpid.engine import warm as compile_engine

    status = compile_engine() if warm else cache_status()
    print(f"engine cache: {status.path}")
    for name, ready in status.warm.items():
        print(
            f"  {name}: {'warm' if ready else 'cold: compiles on first use (nnpid doctor --warm)'}"
        )
    return 0


def _run(args: argparse.Namespace) -> int:
    """The subcommand's exit status; a known failure is one line on stderr."""
    try:
        if args.command == "bench":
            return _bench(args)
        if args.command == "train":
            return _train(args)
        if args.command == "export":
            return _export(args)
        if args.command == "doctor":
            return _doctor(args.warm)
        if args.command == "recording":
            rec = read_recording(args.file, Topics.parse(args.topic))
            print(f"{args.file}: {describe(rec)}")
            return 0
        return _reproduce(args)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except (PlantFailure, Diverged) as exc:  # the run failed: nothing was written
        print(f"error: the run failed: {exc}", file=sys.stderr)
        return 1
    except OutputError as exc:  # writing the outputs failed: nothing half-written is left
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except StoreError as exc:  # the bench's store is busy, from other arguments or damaged
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except BrokenProcessPool:  # the OS killed a worker (out of memory?): a bench's store is intact
        print("error: a worker process died (killed by the system?); run the same command "
              "again (a bench resumes)", file=sys.stderr)  # fmt: skip
        return 1


@contextmanager
def _past_validation() -> Iterator[None]:
    """Once the input is validated, a ValueError is a bug: raised with its traceback."""
    try:
        yield
    except ValueError as exc:
        raise RuntimeError("nnpid failed unexpectedly (a bug: please report it)") from exc


def _notices(quiet: bool) -> None:
    """The library's notices and progress lines (logger "nnpid") go to stderr, one line each;
    --quiet keeps only warnings (e.g. dropped duplicates)."""
    logger = logging.getLogger("nnpid")
    if not logger.handlers:
        logger.addHandler(logging.StreamHandler(sys.stderr))
    logger.setLevel(logging.WARNING if quiet else logging.INFO)


def _config(args: argparse.Namespace) -> Config:
    """The --config file with the command line's overrides (seed, plant)."""
    config = load_config(args.config)
    if args.seed is not None:
        config = replace(config, seed=args.seed)
    plant = config.plant
    if args.plant is not None:
        scenario = plant.scenario if args.plant == plant.kind else "nominal"
        plant = replace(plant, kind=args.plant, scenario=scenario)
    if args.scenario is not None:
        plant = replace(plant, scenario=args.scenario)
    if args.odometry:
        plant = replace(plant, odometry=True)
    if args.model is not None:
        load_model(args.model)  # a bad model file fails here, before any work
        config = replace(config, model=str(args.model.resolve()))
    try:
        config = replace(config, plant=plant)
        config.make_plant()  # an unknown scenario or bad [physics] fails here, before any work
    except ValueError as exc:
        where = f"{args.config} or --plant/--scenario" if args.config else "--plant/--scenario"
        raise ValueError(f"{where}: {exc}") from None
    return config


def _names(option: str, text: str | None, valid: Sequence[str]) -> tuple[str, ...]:
    """A comma list of names checked against `valid` (None: all of them)."""
    if text is None:
        return tuple(valid)
    names = tuple(dict.fromkeys(n.strip() for n in text.split(",") if n.strip()))
    unknown = [n for n in names if n not in valid]
    if unknown or not names:
        raise ValueError(
            f"{option}: unknown {', '.join(unknown) or 'empty list'} (one of {', '.join(valid)})"
        )
    return names


def _reproduce(args: argparse.Namespace) -> int:
    config = _config(args)
    points = None
    controllers = controller_names(with_model=bool(config.model))
    if args.command == "track":
        config, points = config.with_waypoints(
            read_path(args.points, args.path_topic), str(args.points)
        )
        controllers = _names("--controller", args.controller, controller_names(with_model=True))
    if args.record is not None:
        check_target(args.record)
    out = check_out_dir(args.out, args.overwrite)
    curve = config.curve(points if points is not None else config.points(), warn=True)
    work = robot_laps(config, controllers)
    if config.plant != PlantConfig():  # the same experiment on the ideal plant too
        work += robot_laps(replace(config, plant=PlantConfig()), controllers, False)
    try:  # timing errors and the work budget surface here, before any simulation
        config.reference(curve, work, f"laps = {config.laps}, {len(controllers)} controllers")
    except ValueError as exc:
        source = args.points if args.command == "track" else args.config or "path"
        raise ValueError(f"{source}: {exc}") from None
    progress = _Progress(not args.quiet)
    # An unwritable --out fails now, when the staging folder is made.
    with staged(out, args.overwrite, args.command) as tmp:
        # A diverging controller is reported by Diverged in one line, not by numpy's warnings.
        with np.errstate(over="ignore", invalid="ignore"):
            repro = run_experiment(config, controllers, points, progress, jobs=args.jobs)
            baseline = None
            if config.plant != PlantConfig():
                ideal = replace(config, plant=PlantConfig())
                baseline = run_experiment(
                    ideal, controllers, points, discriminating=False, jobs=args.jobs
                )
        progress.close()
        with _past_validation():
            write_outputs(repro, tmp, baseline, args.jobs, partial(progress, "writing"),
                          provenance(config, args.argv), config_toml(config),
                          paper=True if args.command == "reproduce" else None,
                          animate_robot=config.robot if args.animate else None)  # fmt: skip
        progress.close()
        if args.record is not None:
            record_run(args.record, repro.runs[controllers[0]], config.robot)
    if not args.quiet:
        print(_summary(repro))
        print(f"wrote {args.out}/ (report.html, metrics.json, figures, CSVs)")
        if args.record is not None:
            print(f"wrote {args.record} (the run of {controllers[0]}, docs/recording.md)")
    return 0


def _bench(args: argparse.Namespace) -> int:
    config = _config(args)
    suite = SUITES[args.suite]
    for option, value in (("--runs", args.runs), ("--jobs", args.jobs)):
        if value is not None and value < 1:
            raise ValueError(f"{option} must be >= 1, got {value}")
    paths = {
        n: tuple(map(tuple, path_points(n))) for n in _names("--paths", args.paths, suite.paths)
    }
    for file in args.points or ():
        if file.stem in paths or file.stem in suite.paths:
            raise ValueError(f"{file}: path name {file.stem!r} is taken; rename the file")
        waypoints = read_path(file, args.path_topic)
        if waypoints.times is not None:
            logging.getLogger("nnpid").warning(
                "note: %s: bench times every path by [timing]; the recorded times are not used",
                file,
            )
            waypoints = Waypoints(drop_stops(waypoints.points))
        _, points = config.with_waypoints(waypoints, str(file))
        paths[file.stem] = tuple(map(tuple, points))
    # The disturbance axis: the suite's kinematic disturbances, or MuJoCo's physics scenarios.
    scenarios = suite.disturbances if config.plant.kind == "kinematic" else config.scenarios()
    bench = Bench(
        suite=suite,
        runs=args.runs or suite.runs,
        seed=config.seed,
        paths=paths,
        disturbances=_names("--disturbances", args.disturbances, scenarios),
        controllers=_names(
            "--controllers",
            args.controllers,
            suite.controllers + (model_controllers() if config.model else ()),
        ),
        config=config,
    )
    # A bench killed after its outputs were moved into place finishes on the same command.
    overwrite = args.overwrite or unfinished(resolve_out(args.out), bench.manifest())
    if args.record is not None:
        check_target(args.record)
    out = check_out_dir(args.out, overwrite)
    refs = bench.references()  # timing errors surface here, before any simulation
    total = sum(u.count * refs[u.path].n_samples for u in bench.units())
    if total > config.budget:
        cells = len(bench.paths) * len(bench.disturbances) * len(bench.controllers)
        raise over_budget(
            total, config.budget, f"bench --runs {bench.runs} × {cells} cells", kept=False
        )
    with tqdm(total=total, unit="robot-step", unit_scale=True, desc="bench",
              disable=True if args.quiet else None) as bar, _past_validation():  # fmt: skip
        rows = run_bench(bench, out, overwrite, args.jobs or 1, args.throughput, bar.update)
    if args.record is not None:
        with np.errstate(all="ignore"):
            record_run(args.record, first_run(bench), config.robot)
    if not args.quiet:
        failures = sum(row["failed"] for row in rows)
        print(f"{len(rows)} runs, {failures} failed; wrote {args.out}/ (summary.md, results.csv)")
        if args.record is not None:
            first = rows[0]
            print(f"wrote {args.record} (the run {first['scenario']} {first['controller']} seed "
                  f"{first['seed']}, docs/recording.md)")  # fmt: skip
    return 0


def _train(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    recorded = None
    if args.recordings:  # every recording is read and checked before any work
        topics = Topics.parse(args.topic)
        recorded = recorded_pairs([read_recording(f, topics) for f in args.recordings],
                                  config.pid_tv)  # fmt: skip
    out = check_out_dir(args.out, args.overwrite)
    progress = _Progress(not args.quiet)
    with staged(out, args.overwrite, "train") as tmp:  # an unwritable --out fails now
        model, history, valid = train(config, args.seed, recorded, progress)
        progress.close()
        model.save(tmp / "model.json")
        write_training_report(model, history, valid, tmp / "report.html")
    if not args.quiet:
        r2 = ", ".join(f"{v:.4f}" for v in model.info["validation"]["r2"])
        print(f"held-out R² (u_1, u_2): {r2}; {history.seconds:.1f} s")
        print(f"wrote {args.out}/ (model.json, report.html)")
    return 0


def _export(args: argparse.Namespace) -> int:
    config = load_config(args.config)
    model = load_model(args.model)
    out = check_out_dir(args.out, args.overwrite)
    with staged(out, args.overwrite, "export") as tmp, _past_validation():
        names = [p.name for p in write_export(model, args.format, tmp, config.timing.dt,
                                              config.robot, args.precision)]  # fmt: skip
    if not args.quiet:
        print(f"wrote {args.out}/ ({', '.join(names)}; docs/deploy.md)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
