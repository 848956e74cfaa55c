"""The command line: the arguments parsed, then one library call per subcommand (workflows.py),
and the exception classes of failures.py mapped to exit statuses, here and nowhere else.

Building the parser imports only light modules (the names of controllers, paths, scenarios):
`nnpid --help` imports no numpy; the work's modules are imported after the arguments are parsed.
"""

from __future__ import annotations

import argparse
import sys
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

import nnpid
from nnpid.bench.suite import SUITES
from nnpid.controllers.registry import controller_names, model_controllers
from nnpid.failures import BadInput, RunFailed
from nnpid.interrupts import Terminated, exit_status, signals_as_exceptions
from nnpid.names import (
    DISTURBANCES,
    EXECUTORS,
    EXPORT_FORMATS,
    EXPORT_PRECISIONS,
    PHYSICS_SCENARIO_NAMES,
    TUNABLE,
)

DESCRIPTION = """\
Trajectory tracking for differential-drive robots: the paper's NN-PID (a perceptron trained
online to imitate a time-varying PID), its teacher PID-TV, Kanayama, Nav2's Regulated Pure
Pursuit and an LTV-MPC, on the paper's path or yours, with ROS 2 data in and out.
Run 'nnpid COMMAND --help' for a command's options and an example; docs/ explains each part."""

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
    "tune": "example:\n  nnpid tune --out tuned/ --controller pid_tv --trials 100\n"
    "  nnpid bench --out check/ --config tuned/best.toml --paths paper --disturbances combined "
    "--runs 200 --seed 1000\n"
    "  nnpid tune --out t2/ --controller nn_pid --trials 60 --storage "
    "postgresql://user@host/db --study shared",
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
    parser.add_argument("--version", action="version", version=f"nnpid {nnpid.__version__}")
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
            "--jobs", type=_at_least(1),
            help="worker processes for the runs and figures (default: every core)",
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
    export.add_argument("--format", required=True, choices=EXPORT_FORMATS, help="what to write")
    export.add_argument("--out", type=Path, required=True, help="output folder (created)")
    export.add_argument(
        "--precision", choices=EXPORT_PRECISIONS, default="double",
        help="number type of the ONNX graph / the C code (default: double)",
    )  # fmt: skip
    export.add_argument(
        "--config", type=Path, help="TOML file: [timing] dt and [robot] (wheel limit) for C"
    )
    export.add_argument("--overwrite", action="store_true", help="replace an earlier export")
    export.add_argument("--quiet", action="store_true", help="no summary")
    bench = command("bench", "compare controllers over a suite of paths and disturbances",
                    [common])  # fmt: skip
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
    bench.add_argument(
        "--jobs", type=int,
        help="worker processes (default: 1; with --executor dask and no --address, the local "
        "cluster's, default: every core)",
    )  # fmt: skip
    bench.add_argument(
        "--executor", choices=EXECUTORS, default="local",
        help="where the runs are simulated: local processes (--jobs) or a Dask distributed "
        "cluster (default: local; docs/benchmark.md)",
    )  # fmt: skip
    bench.add_argument(
        "--address", metavar="ADDR",
        help="--executor dask: the scheduler to use, e.g. tcp://10.0.0.5:8786 (default: start a "
        "local cluster)",
    )  # fmt: skip
    bench.add_argument(
        "--throughput", action="store_true",
        help="also measure the engine's throughput into bench.json (about 10 s more)",
    )  # fmt: skip
    bench.add_argument("--no-throughput", action="store_true", help=argparse.SUPPRESS)  # default
    tune = command(
        "tune", "tune a controller's gains with optuna on bench cells (docs/tuning.md)", []
    )
    tune.add_argument(
        "--out",
        type=Path,
        required=True,
        help="output folder: best.toml, report.html, trials.csv, the study",
    )
    tune.add_argument(
        "--controller",
        required=True,
        metavar="NAME",
        help=f"the controller to tune: one of {', '.join(TUNABLE)}",
    )
    tune.add_argument(
        "--trials",
        type=_at_least(1),
        required=True,
        help="finished trials the study is to have (a resumed one goes on)",
    )
    tune.add_argument(
        "--storage",
        metavar="URL",
        help="optuna storage, any SQLAlchemy URL, e.g. postgresql://user:pw@host/db to share a "
        "study between machines (default: sqlite in --out)",
    )
    tune.add_argument("--study", metavar="NAME", help="the study's name (default: the controller)")
    tune.add_argument(
        "--paths",
        metavar="NAMES",
        default="paper",
        help="comma list of the bench's paths (default: paper)",
    )
    tune.add_argument(
        "--disturbances",
        metavar="NAMES",
        default="combined",
        help="comma list of the bench's disturbances (default: combined)",
    )
    tune.add_argument(
        "--runs", type=_at_least(1), default=30, help="seeded runs per cell and trial (default: 30)"
    )
    tune.add_argument(
        "--batch",
        type=_at_least(1),
        default=4,
        help="trials evaluated at once (default: 4); with the same sampler seed the "
        "same batch gives the same trials",
    )
    tune.add_argument(
        "--executor",
        choices=EXECUTORS,
        default="local",
        help="where the runs are simulated (as for bench)",
    )
    tune.add_argument("--address", metavar="ADDR", help="--executor dask: the scheduler")
    tune.add_argument("--jobs", type=_at_least(1), help="worker processes (as for bench)")
    tune.add_argument(
        "--seed",
        type=_at_least(0),
        help="the bench seed of the trials' runs, and the sampler's (default: 0)",
    )
    tune.add_argument(
        "--sampler-seed",
        type=_at_least(0),
        help="the TPE sampler's seed (default: --seed); give each machine sharing a study its own",
    )
    tune.add_argument("--config", type=Path, help="TOML file of the values not tuned")
    tune.add_argument(
        "--overwrite",
        action="store_true",
        help="start the study in --out afresh (a --storage study is never deleted)",
    )
    tune.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    doctor = command("doctor", "where the compiled engine is cached and whether it is warm", [])
    doctor.add_argument("--warm", action="store_true", help="compile the engine now, once")
    return parser


BUG_REPORT = (
    "nnpid {version}: this is a bug, not a problem with your input; please report it with the "
    "command line and the traceback above"
)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line `argv` (default: sys.argv); returns the exit status: 0, 2 for bad
    input, 1 for a failed run, 130/143 for SIGINT/SIGTERM, 70 for a bug (with its traceback)."""
    with signals_as_exceptions():
        command = None
        try:  # a signal while the arguments are parsed is an interrupt too
            args = _parser().parse_args(argv)
            command = args.command
            _notices(getattr(args, "quiet", False))  # not every subcommand has --quiet
            return _run(args, list(sys.argv[1:] if argv is None else argv))
        except (KeyboardInterrupt, Terminated) as exc:
            hint = ": run the same command again to resume" if command == "bench" else ""
            print(f"interrupted{hint}", file=sys.stderr)
            return exit_status(exc)
        except BadInput as exc:  # nothing was done
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except RunFailed as exc:  # nothing half-written is left
            print(f"error: {exc}", file=sys.stderr)
            return 1
        except Exception:
            import traceback

            traceback.print_exc()
            print(BUG_REPORT.format(version=nnpid.__version__), file=sys.stderr)
            return 70  # EX_SOFTWARE of sysexits.h


def _run(args: argparse.Namespace, argv: list[str]) -> int:
    """The subcommand's library call (workflows.py, imported now: the heavy modules, a second
    or two, said on a terminal so that it is not a silence)."""
    if not getattr(args, "quiet", False) and sys.stderr.isatty():
        with _loading():
            from nnpid import workflows
    else:
        from nnpid import workflows

    options = vars(args)
    command = options.pop("command")
    if command in ("reproduce", "track", "bench"):
        options["argv"] = argv  # for the provenance
    getattr(workflows, command)(**options)
    return 0


@contextmanager
def _loading() -> Iterator[None]:
    """A line "nnpid: loading … N s" on stderr, its clock redrawn while the block runs, then
    erased."""
    stop, start = threading.Event(), time.monotonic()

    def tell() -> None:
        while True:
            seconds = time.monotonic() - start
            print(f"\rnnpid: loading … {seconds:.0f} s", end="", file=sys.stderr, flush=True)
            if stop.wait(0.5):
                return

    thread = threading.Thread(target=tell, name="nnpid-loading", daemon=True)
    thread.start()
    try:
        yield
    finally:
        stop.set()
        thread.join()
        print("\r\033[K", end="", file=sys.stderr, flush=True)  # the line erased


def _notices(quiet: bool) -> None:
    """The library's notices and progress lines (logger "nnpid") go to stderr, one line each;
    --quiet keeps only warnings (e.g. dropped duplicates)."""
    import logging

    logger = logging.getLogger("nnpid")
    if not logger.handlers:
        logger.addHandler(logging.StreamHandler(sys.stderr))
    logger.setLevel(logging.WARNING if quiet else logging.INFO)


if __name__ == "__main__":
    raise SystemExit(main())
