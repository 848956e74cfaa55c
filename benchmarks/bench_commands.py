"""Issue 9 §2's command-level targets, timed as a user runs them (docs/engine.md).

    nice -n 10 python benchmarks/bench_commands.py [--repeat 2] [--only reproduce,track]

In a fresh temporary folder: writes Table 2's way-points as paper.csv, then runs each command
`--repeat` times after one untimed warm-up run (so the engine's cache and the OS's file cache
are warm), each into a new output folder, and prints for each run its wall time, its user +
system CPU time (the command and its worker processes) and the load average before it:

- `python -c "import nnpid"` (target: unchanged, 0.04 s), `nnpid --help` (≤ 0.3 s);
- `nnpid reproduce --out DIR --quiet` (≤ 2.5 s);
- `nnpid track --points paper.csv --controller nn_pid --out DIR --quiet` (≤ 1.5 s).

The machine's other load inflates wall time (2 cores shared): report the load with the figure.
"""

from __future__ import annotations

import argparse
import os
import resource
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from nnpid.config import Config

NNPID = str(Path(sys.executable).with_name("nnpid"))
TIMEOUT_S = 900  # one command, at most
COMMANDS = {
    "import": [sys.executable, "-c", "import nnpid"],
    "help": [NNPID, "--help"],
    "reproduce": [NNPID, "reproduce", "--out", "{out}", "--quiet"],
    "track": [
        NNPID,
        "track",
        "--points",
        "{points}",
        "--controller",
        "nn_pid",
        "--out",
        "{out}",
        "--quiet",
    ],  # fmt: skip
}


def write_points(path: Path) -> None:
    """Table 2's way-points as a CSV that `--points` reads."""
    rows = [f"{float(x)!r},{float(y)!r}" for x, y in Config().points()]
    path.write_text("x,y\n" + "\n".join(rows) + "\n")


def timed(args: list[str]) -> tuple[float, float]:
    """Wall seconds and the user + system CPU seconds of the command and its children."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run(args, check=True, stdout=subprocess.DEVNULL, timeout=TIMEOUT_S)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=2)
    parser.add_argument("--only", default=",".join(COMMANDS))
    args = parser.parse_args()
    with tempfile.TemporaryDirectory(prefix="nnpid-bench-commands-") as tmp:
        folder = Path(tmp)
        points = folder / "paper.csv"
        write_points(points)
        for name in args.only.split(","):
            for i in range(args.repeat + 1):
                out = folder / f"{name}_{i}"
                command = [a.format(out=out, points=points) for a in COMMANDS[name]]
                load = os.getloadavg()[0]
                wall, cpu = timed(command)
                what = "warm-up" if i == 0 else f"run {i}"
                print(f"{name:<10} {what:<8} {wall:7.2f} s wall {cpu:7.2f} s user+sys "
                      f"(load {load:.1f})  $ {shlex.join(command)}", flush=True)  # fmt: skip


if __name__ == "__main__":
    main()
