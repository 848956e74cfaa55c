"""Issue 8 §4's target: a model trained only from recordings of `pid_tv`, frozen, on paper/combined.

    nice -n 10 python benchmarks/recording_target.py [--runs 100] [--seeds 3] [--keep DIR]
                                                     [--epochs 400 --patience 30]

In a fresh temporary folder (or `--keep DIR`, which must not exist), runs the `nnpid` commands
of docs/recording.md and prints each before running it:
1. the way-points of paper, lemniscate, s_curve and tight_turn as CSV files;
2. `nnpid track --points P.csv --controller pid_tv --scenario combined --seed S --record
   rec_P_S.mcap` for every path and seed 0 … seeds − 1;
3. `nnpid train --from rec_*.mcap ... --out model` (no simulated data, no DAgger), with
   `--config train.toml` holding `[train] recorded_epochs, recorded_patience` when
   `--epochs`/`--patience` are given (defaults 400 and 30: the simulated round's 30 and 6 are
   360 Adam steps on the ~6 000 recorded pairs, and that fit stops still improving);
4. `nnpid bench --paths paper --disturbances combined --controllers pid_tv,nn_pid_frozen
   --model model/model.json --runs N`;
then the p95 final-lap max δ of both controllers, their ratio (target ≤ 1.5) and the failures.
"""

from __future__ import annotations

import argparse
import csv
import json
import shlex
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from nnpid.trajectory.paths import path_points

PATHS = ("paper", "lemniscate", "s_curve", "tight_turn")
NNPID = str(Path(sys.executable).with_name("nnpid"))


def run(args: list[str], cwd: Path) -> None:
    print("$", shlex.join(["nnpid", *args[1:]]), flush=True)
    subprocess.run(args, cwd=cwd, check=True, stdout=subprocess.DEVNULL)


def measure(folder: Path, runs: int, seeds: int, fit: dict[str, int]) -> None:
    recordings = []
    for path in PATHS:
        points = folder / f"{path}.csv"
        np.savetxt(points, path_points(path), delimiter=",", header="x,y", comments="")
        for seed in range(seeds):
            rec = f"rec_{path}_{seed}.mcap"
            run([NNPID, "track", "--points", points.name, "--controller", "pid_tv", "--scenario",
                 "combined", "--seed", str(seed), "--out", f"track_{path}_{seed}", "--quiet",
                 "--record", rec], folder)  # fmt: skip
            recordings += ["--from", rec]
    config: list[str] = []
    if fit:
        (folder / "train.toml").write_text(
            "[train]\n" + "".join(f"{k} = {v}\n" for k, v in fit.items())
        )
        print("# train.toml: " + ", ".join(f"{k} = {v}" for k, v in fit.items()))
        config = ["--config", "train.toml"]
    run([NNPID, "train", *recordings, *config, "--out", "model", "--quiet"], folder)
    run([NNPID, "bench", "--paths", "paper", "--disturbances", "combined", "--controllers",
         "pid_tv,nn_pid_frozen", "--model", "model/model.json", "--runs", str(runs), "--jobs", "2",
         "--no-throughput", "--quiet", "--out", "bench"], folder)  # fmt: skip
    final: dict[str, list[float]] = {}
    failed: dict[str, int] = {}
    with (folder / "bench" / "results.csv").open() as f:
        for row in csv.DictReader(f):
            bad = row["failed"] in ("1", "True", "true")
            value = np.inf if bad else float(row["max_position_error_final_m"])
            final.setdefault(row["controller"], []).append(value)
            failed[row["controller"]] = failed.get(row["controller"], 0) + bad
    p95 = {c: float(np.percentile(v, 95, method="inverted_cdf")) for c, v in final.items()}
    ratio = p95["nn_pid_frozen"] / p95["pid_tv"]
    r2 = json.loads((folder / "model" / "model.json").read_text())["validation"]["r2"]
    print(f"\nheld-out R² {r2[0]:.3f}, {r2[1]:.3f}")
    print(f"paper/combined, {runs} runs: p95 final-lap max δ nn_pid_frozen "
          f"{p95['nn_pid_frozen'] * 1e3:.2f} mm, pid_tv {p95['pid_tv'] * 1e3:.2f} mm, "
          f"ratio {ratio:.3f} (target ≤ 1.5); failures {failed}")  # fmt: skip


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=100)
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--keep", type=Path, help="work in this new folder and keep it")
    parser.add_argument("--epochs", type=int, help="[train] recorded_epochs of the fit")
    parser.add_argument("--patience", type=int, help="[train] recorded_patience of the fit")
    args = parser.parse_args()
    given = (("recorded_epochs", args.epochs), ("recorded_patience", args.patience))
    fit = {k: v for k, v in given if v}
    if args.keep is not None:
        args.keep.mkdir(parents=True)
        measure(args.keep, args.runs, args.seeds, fit)
    else:
        with tempfile.TemporaryDirectory() as folder:
            measure(Path(folder), args.runs, args.seeds, fit)


if __name__ == "__main__":
    main()
