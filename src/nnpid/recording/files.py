"""Recording files by suffix (.csv: CSV; .mcap, .db3 or a rosbag2 folder: ROS 2), written
atomically: into a temporary sibling first, then linked into place, never over an existing file.
"""

from __future__ import annotations

import os
import shutil
import tempfile
from pathlib import Path

import numpy as np

from nnpid.outdir import OutputError
from nnpid.recording.recording import Recording, from_run
from nnpid.recording.table import format_csv, read_csv
from nnpid.recording.topics import Topics
from nnpid.robot import Robot
from nnpid.sim import Run
from nnpid.trajectory.points import Waypoints, read_csv_path

WRITABLE = (".mcap", ".csv")


def read_recording(path: Path, topics: Topics | None = None) -> Recording:
    """The recording in `path`: a CSV file, an MCAP or db3 file, or a rosbag2 folder."""
    if not path.exists():
        raise ValueError(f"{path}: no such file")
    if path.suffix.lower() == ".csv":
        return read_csv(path)
    from nnpid.recording.bag import read_bag  # rosbags, only for a bag

    return read_bag(path, topics or Topics())


def read_path(path: Path, topic: str | None = None) -> Waypoints:
    """The way-points of `--points FILE`: a CSV (trajectory/points.py) or a bag (bag.py:
    a nav_msgs/Path or the poses of an Odometry or PoseStamped topic, `topic`)."""
    if not path.exists():
        raise ValueError(f"{path}: no such file")
    if path.suffix.lower() == ".csv":
        return read_csv_path(path)
    if path.is_dir() or path.suffix.lower() in (".mcap", ".db3"):
        from nnpid.recording.bag import read_bag_path

        return read_bag_path(path, topic)
    raise ValueError(f"{path}: a path is a .csv, .mcap or .db3 file or a rosbag2 folder")


def check_target(path: Path) -> None:
    """A recording can be written to `path`: a known suffix, an existing folder, a new name."""
    if path.suffix.lower() not in WRITABLE:
        raise ValueError(f"{path}: a recording is written as {' or '.join(WRITABLE)}")
    if not path.parent.is_dir():
        raise ValueError(f"{path}: folder {path.parent} does not exist")
    if path.exists() or path.is_symlink():
        raise ValueError(f"{path}: exists; remove it or choose another name")


def write_recording(
    path: Path, rec: Recording, topics: Topics | None = None, twist: np.ndarray | None = None
) -> None:
    """Write `rec` to the new file `path` (.csv or .mcap; twist: see bag.write_bag)."""
    check_target(path)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", dir=path.parent))
    try:
        if path.suffix.lower() == ".csv":
            written = tmp / path.name
            written.write_text(format_csv(rec), encoding="utf-8")
        else:
            from nnpid.recording.bag import write_bag

            written = write_bag(tmp / "bag", rec, topics or Topics(), twist)
        try:
            os.link(written, path)  # atomic and never replaces: fails if path appeared meanwhile
        except FileExistsError:
            raise ValueError(f"{path}: exists; remove it or choose another name") from None
    except OSError as exc:
        raise OutputError(path, exc) from None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def record_run(path: Path, run: Run, robot: Robot) -> None:
    """Write the single-robot `run` to `path`, /odom's twist from its realised wheel speeds."""
    write_recording(path, from_run(run), twist=np.column_stack(robot.body_velocity(run.wheel)))
