"""The longest silence of a command's progress on a terminal (issue 10 §4: never more than 1 s).

    python benchmarks/progress_silence.py -- nnpid track --points P.csv --controller nn_pid --out D

Runs the command with its stdout and stderr on a pseudo-terminal of 120 × 40 characters (so its
progress bars draw, as for a user: on a terminal of size 0 × 0 tqdm draws nothing) and prints
the longest time between two writes, after the first and before the last (the start-up before
the first bar and the end after the summary are not progress), with the text written just
before that silence.
"""

from __future__ import annotations

import argparse
import fcntl
import os
import pty
import select
import struct
import subprocess
import sys
import termios
import time


def silences(argv: list[str]) -> tuple[float, str, float, int]:
    """(longest gap between writes in s, the text written before it, wall time, exit status)."""
    leader, follower = pty.openpty()
    fcntl.ioctl(follower, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    start = time.perf_counter()
    process = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=follower, stderr=follower)
    os.close(follower)
    stamps: list[tuple[float, bytes]] = []
    while True:
        ready, _, _ = select.select([leader], [], [], 0.05)
        if ready:
            try:
                chunk = os.read(leader, 65536)
            except OSError:  # the terminal closed: the command ended
                break
            if not chunk:
                break
            stamps.append((time.perf_counter(), chunk))
        elif process.poll() is not None:
            break
    status = process.wait()
    wall = time.perf_counter() - start
    os.close(leader)
    gap, before = 0.0, ""
    for (t0, text), (t1, _) in zip(stamps, stamps[1:], strict=False):
        if t1 - t0 > gap:
            gap, before = t1 - t0, text.decode(errors="replace")
    return gap, before, wall, status


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("command", nargs=argparse.REMAINDER, help="-- COMMAND ARGS…")
    args = parser.parse_args()
    argv = args.command[1:] if args.command[:1] == ["--"] else args.command
    if not argv:
        parser.error("give the command after --")
    gap, before, wall, status = silences(argv)
    last = before.replace("\r", "\n").strip().splitlines()[-1:] or [""]
    print(f"longest silence: {gap:.2f} s (after: {last[0][:90]!r}); {wall:.1f} s in all; "
          f"exit {status}")  # fmt: skip
    sys.exit(1 if status else 0)


if __name__ == "__main__":
    main()
