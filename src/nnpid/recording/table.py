"""A recording as CSV: one row per sample, one column per signal, SI units in the column names.

The writer names the columns by :data:`COLUMNS` (t_s, x_m, ..., omega_d_radps) and prints
floats shortest-round-trip, so a read gives back the same numbers bit for bit. The reader also
accepts the plain names (t, x, y, theta, v, omega, x_d, ...), in any order and case, separated
by commas, semicolons or tabs; other columns are ignored.
"""

from __future__ import annotations

import csv
import io
from pathlib import Path

import numpy as np

from nnpid.recording.recording import SIGNALS, Recording, RecordingError

COLUMNS = {
    "t": "t_s",
    "x": "x_m",
    "y": "y_m",
    "theta": "theta_rad",
    "v": "v_mps",
    "omega": "omega_radps",
    "x_d": "x_d_m",
    "y_d": "y_d_m",
    "theta_d": "theta_d_rad",
    "v_d": "v_d_mps",
    "omega_d": "omega_d_radps",
}


def format_csv(recording: Recording) -> str:
    """The CSV text of `recording` (header of :data:`COLUMNS`, floats shortest-round-trip)."""
    columns = recording.columns()
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(COLUMNS[s] for s in SIGNALS)
    for row in zip(*(columns[s].tolist() for s in SIGNALS), strict=True):
        writer.writerow(repr(value) for value in row)
    return buffer.getvalue()


def read_csv(path: Path) -> Recording:
    """The recording in CSV file `path`; a bad file raises ValueError naming it and the column."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: cannot be read ({exc})") from None
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines:
        raise ValueError(f"{path}: the file is empty")
    delimiter = next((d for d in ",;\t" if d in lines[0]), ",")
    rows = list(csv.reader(lines, delimiter=delimiter))
    header = [cell.strip().lower() for cell in rows[0]]
    where: dict[str, int] = {}
    for signal in SIGNALS:
        found = [i for i, name in enumerate(header) if name in (COLUMNS[signal], signal)]
        if not found:
            raise ValueError(f"{path}: column {COLUMNS[signal]} (or {signal}): missing")
        if len(found) > 1:
            raise ValueError(f"{path}: column {COLUMNS[signal]}: given {len(found)} times")
        where[signal] = found[0]
    values = {signal: np.empty(len(rows) - 1) for signal in SIGNALS}
    for k, row in enumerate(rows[1:]):
        if len(row) != len(header):
            raise ValueError(
                f"{path}: line {k + 2}: {len(row)} fields, the header has {len(header)}"
            )
        for signal, i in where.items():
            try:
                values[signal][k] = float(row[i])
            except ValueError:
                raise ValueError(
                    f"{path}: column {header[i]}: line {k + 2}: {row[i]!r} is not a number"
                ) from None
    try:
        return Recording.from_columns(values)
    except RecordingError as exc:
        raise ValueError(f"{path}: column {header[where[exc.signal]]}: {exc.problem}") from None
