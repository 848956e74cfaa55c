"""What can go wrong, in the classes the command line reports (cli.py maps them to exit
statuses in one place: BadInput 2, RunFailed 1, an interrupt 130/143, anything else is a bug:
its traceback and a line asking for a report).

Raise :class:`BadInput` where input is validated (a file, a field, an option the user gave),
before any work; a ValueError raised anywhere else is a programming error, not bad input.
"""

from __future__ import annotations


class NnpidError(Exception):
    """An anticipated failure, reported as one line ``error: …`` without a traceback."""


class BadInput(NnpidError, ValueError):
    """The user's input is wrong; the message names the file, field or option and the problem.

    A ValueError too, so that library callers catching ValueError keep working."""


class RunFailed(NnpidError, RuntimeError):
    """The work failed (a run diverged or its plant failed, the outputs could not be written, a
    worker process died); nothing half-written is left."""
