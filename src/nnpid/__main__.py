"""The `nnpid` command (and `python -m nnpid`): signals are handled before the heavy imports.

Importing the command line takes seconds (numpy, numba, matplotlib); a Ctrl-C meanwhile gives
the same one-line message and exit status as one during the work.
"""

from __future__ import annotations

import sys

from nnpid.interrupts import Terminated, exit_status, signals_as_exceptions


def main() -> int:
    with signals_as_exceptions():
        try:
            from nnpid.cli import main as cli
        except (KeyboardInterrupt, Terminated) as exc:
            print("interrupted", file=sys.stderr)
            return exit_status(exc)
        return cli()


if __name__ == "__main__":
    raise SystemExit(main())
