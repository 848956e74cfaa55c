"""Recordings of a robot driving (pose, commands, reference) as CSV or ROS 2 bags.

docs/recording.md describes the formats."""

from nnpid.recording.files import (
    check_target,
    read_path,
    read_recording,
    record_run,
    write_recording,
)
from nnpid.recording.recording import Recording, RecordingError
from nnpid.recording.topics import Topics

__all__ = [
    "Recording",
    "RecordingError",
    "Topics",
    "check_target",
    "read_path",
    "read_recording",
    "record_run",
    "write_recording",
]
