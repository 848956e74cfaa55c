"""Per-cell ratio of two controllers' p95 final-lap max δ in a finished bench (issue 8 §3–§5).

    python benchmarks/bench_ratios.py BENCH_DIR [BENCH_DIR ...] [--controller nn_pid_frozen]
                                      [--baseline pid_tv] [--limit 1.3]

Reads BENCH_DIR/results.csv (`nnpid bench`; several folders of the same --runs and --seed may
hold different controllers: a cell's draws depend on the seed, path, disturbance and batch
only, never on the controller), and prints a markdown table with one row per
disturbance and one column per path: p95 (inverted CDF, failed runs as ∞, as the bench's
summary) of `max_position_error_final_m` of the controller divided by the baseline's, the
failures of each, and the cells above `--limit`.
"""

from __future__ import annotations

import argparse
import csv
from collections import defaultdict
from pathlib import Path

import numpy as np


def p95(values: list[float]) -> float:
    return float(np.percentile(values, 95, method="inverted_cdf"))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("bench", type=Path, nargs="+")
    parser.add_argument("--controller", default="nn_pid_frozen")
    parser.add_argument("--baseline", default="pid_tv")
    parser.add_argument("--limit", type=float, default=1.3)
    args = parser.parse_args()
    cells: dict[tuple[str, str, str], list[float]] = defaultdict(list)
    failures: dict[str, int] = defaultdict(int)
    for folder in args.bench:
        with (folder / "results.csv").open() as f:
            for row in csv.DictReader(f):
                failed = row["failed"] in ("1", "True", "true")
                failures[row["controller"]] += failed
                value = row["max_position_error_final_m"]
                value_f = np.inf if failed or value == "" else float(value)
                cells[(row["controller"], row["path"], row["disturbance"])].append(value_f)
    paths = sorted({p for _, p, _ in cells}, key=lambda p: (p.startswith("random"), p))
    disturbances = sorted({d for _, _, d in cells})
    ratios: dict[tuple[str, str], float] = {}
    for path in paths:
        for dist in disturbances:
            a = cells.get((args.controller, path, dist))
            b = cells.get((args.baseline, path, dist))
            if a and b:
                ratios[(path, dist)] = p95(a) / p95(b)
    runs = len(next(iter(cells.values())))
    print(f"p95 final-lap max δ, {args.controller} / {args.baseline}, {runs} runs per cell\n")
    print("| disturbance | " + " | ".join(paths) + " | max |")
    print("| :--- |" + " ---: |" * (len(paths) + 1))
    for dist in disturbances:
        row = [ratios.get((p, dist), np.nan) for p in paths]
        print(f"| {dist} | " + " | ".join(f"{r:.3f}" for r in row) + f" | {np.nanmax(row):.3f} |")
    over = sorted(((r, c) for c, r in ratios.items() if r > args.limit), reverse=True)
    print(f"\nfailures: {dict(failures)}; total runs {sum(len(v) for v in cells.values())}")
    print(f"cells ≤ {args.limit}: {len(ratios) - len(over)} of {len(ratios)}")
    for r, (path, dist) in over:
        a = p95(cells[(args.controller, path, dist)])
        b = p95(cells[(args.baseline, path, dist)])
        print(f"- {path}/{dist}: {r:.3f} ({a * 1e3:.3g} mm against {b * 1e3:.3g} mm)")


if __name__ == "__main__":
    main()
