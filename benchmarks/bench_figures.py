"""CPU time of each report figure, drawn and written as `reproduce` / `track` do (docs/outputs.md).

    nice -n 10 python benchmarks/bench_figures.py [--repeat 3] [--controllers nn_pid]

Runs the experiment once (default: every controller of `nnpid reproduce`; `--controllers
nn_pid` gives `track --controller nn_pid`'s figures), draws one figure untimed (fonts and
mathtext warm), then writes each figure of ``nnpid.report.figures.FIGURES`` `--repeat` times
into a temporary folder and prints the least CPU time (`time.process_time`) per figure, its
PNG size, the sum, and the load average before and after. CPU time, not wall time: the
machine's other load inflates wall time (it still inflates CPU time somewhat on shared cores).
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from nnpid.config import Config
from nnpid.controllers.registry import controller_names
from nnpid.experiment import run_experiment
from nnpid.report.figures import FIGURES, write_figure


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3)
    parser.add_argument("--controllers", help="comma list (default: reproduce's controllers)")
    args = parser.parse_args()
    names = tuple(args.controllers.split(",")) if args.controllers else controller_names(False)
    repro = run_experiment(Config(), names, jobs=1)
    with tempfile.TemporaryDirectory(prefix="nnpid-bench-figures-") as tmp:
        folder = Path(tmp)
        write_figure(repro, "fig04_cost", folder / "warm-up.png", True)
        print(f"load {os.getloadavg()[0]:.2f}; controllers {','.join(names)}")
        total = 0.0
        for stem in FIGURES:
            path = folder / f"{stem}.png"
            best = float("inf")
            for _ in range(args.repeat):
                start = time.process_time()
                write_figure(repro, stem, path, True)
                best = min(best, time.process_time() - start)
            total += best
            print(f"{stem:<26} {best:6.3f} s CPU {path.stat().st_size / 1e3:7.1f} kB", flush=True)
        print(
            f"{'all ' + str(len(FIGURES)):<26} {total:6.3f} s CPU (load {os.getloadavg()[0]:.2f})"
        )


if __name__ == "__main__":
    main()
