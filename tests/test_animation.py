"""Tests for nnpid.report.animation: frame count, timing, what is drawn where, errors."""

from __future__ import annotations

import shutil
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from nnpid.config import Config
from nnpid.controllers.pid_tv import PidTv
from nnpid.plants.kinematic import KinematicPlant
from nnpid.report import animation
from nnpid.report.animation import SIZE_PX, animate, frame_count, preferred_suffix
from nnpid.robot import Robot
from nnpid.sim import Run, simulate
from nnpid.trajectory.reference import Reference


@pytest.fixture(scope="module")
def run(circle: Reference) -> Run:
    """The first 23 samples (2.2 s) of PID-TV on the unit circle."""
    full = simulate(PidTv(Config().pid_tv), KinematicPlant(), circle)
    return full.select(np.arange(len(full.t)) < 23)


def gif_frames(path: Path) -> tuple[int, list[int], tuple[int, int]]:
    """(number of frames, each frame's duration in ms, size) of a GIF."""
    with Image.open(path) as im:
        durations = []
        for k in range(im.n_frames):
            im.seek(k)
            durations.append(im.info["duration"])
        return im.n_frames, durations, im.size


def frame_rgb(path: Path, k: int) -> np.ndarray:
    with Image.open(path) as im:
        im.seek(k)
        return np.asarray(im.convert("RGB")).astype(int)


@pytest.mark.parametrize(
    "n_samples, stride, expected",
    [(23, 1, 23), (23, 3, 8), (23, 22, 2), (23, 23, 1), (23, 50, 1), (7, 2, 4), (1, 1, 1)],
)
def test_gif_has_the_documented_number_of_frames(run, tmp_path, n_samples, stride, expected):
    part = run.select(np.arange(len(run.t)) < n_samples)
    out = tmp_path / "run.gif"
    written = animate(part, out, stride=stride, fps=5)
    n_frames, durations, size = gif_frames(out)
    assert written == n_frames == frame_count(n_samples, stride) == expected
    assert durations == [200] * expected  # 1000 / fps ms
    assert size == (SIZE_PX, SIZE_PX)
    assert [p.name for p in tmp_path.iterdir()] == ["run.gif"]  # no partial file left


def test_gif_is_a_function_of_the_run(run, tmp_path):
    a, b = tmp_path / "a.gif", tmp_path / "b.gif"
    animate(run, a, stride=4)
    animate(run, b, stride=4)
    assert a.read_bytes() == b.read_bytes()
    still = replace(run, pose=np.repeat(run.pose[:1], len(run.t), axis=0))
    animate(still, b, stride=4)
    assert a.read_bytes() != b.read_bytes()


def _centroid(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    assert len(rows) > 20
    return np.array([cols.mean(), rows.mean()])  # (x right, y down) in pixels


@pytest.mark.parametrize(
    "theta, direction", [(0.0, (1, 0)), (np.pi, (-1, 0)), (np.pi / 2, (0, -1))]
)
def test_footprint_and_heading_are_drawn_at_the_recorded_pose(run, tmp_path, theta, direction):
    """A robot parked right of the path's centre, heading theta: the arrow points that way."""
    k = len(run.t)
    centre = run.pose_d[:, :2].mean(axis=0)
    pose = np.tile([centre[0] + 0.5, centre[1], theta], (k, 1))
    out = tmp_path / "parked.gif"
    animate(replace(run, pose=pose), out, robot=Robot(), stride=k)
    rgb = frame_rgb(out, 0)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    arrow = (r < 60) & (g < 60) & (b > 90)  # navy
    body = (abs(r - 176) < 25) & (abs(g - 206) < 25) & (abs(b - 229) < 25)  # 35 % tab:blue
    body_at, arrow_at = _centroid(body), _centroid(arrow)
    assert body_at[0] > SIZE_PX / 2 + 20  # right of the image centre, like the pose
    heading = (arrow_at - body_at) / np.linalg.norm(arrow_at - body_at)
    assert heading @ np.array(direction) > 0.9


def test_animation_arguments_are_checked(run, tmp_path, monkeypatch):
    with pytest.raises(ValueError, match="must end with .gif or .mp4"):
        animate(run, tmp_path / "run.avi")
    with pytest.raises(ValueError, match="animation stride must be an integer >= 1, got 0"):
        animate(run, tmp_path / "run.gif", stride=0)
    with pytest.raises(ValueError, match="animation fps must be an integer >= 1, got 0"):
        animate(run, tmp_path / "run.gif", fps=0)
    with pytest.raises(ValueError, match=r"path_xy must be an \(N, 2\) array"):
        animate(run, tmp_path / "run.gif", path_xy=np.zeros((4, 3)))
    per_robot = ("pose", "e", "e_r", "v", "omega", "wheel")
    batch = replace(run, **{f: np.stack([getattr(run, f)] * 2) for f in per_robot}, extra={})
    with pytest.raises(ValueError, match="single-robot run"):
        animate(batch, tmp_path / "run.gif")
    monkeypatch.setattr(animation.shutil, "which", lambda name: None)
    assert preferred_suffix() == ".gif"
    with pytest.raises(ValueError, match="MP4 needs ffmpeg"):
        animate(run, tmp_path / "run.mp4")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.skipif(shutil.which("ffmpeg") is None, reason="ffmpeg not installed")
def test_mp4_when_ffmpeg_is_available(run, tmp_path):
    out = tmp_path / "run.mp4"
    assert animate(run, out, stride=2) == frame_count(len(run.t), 2)
    assert out.stat().st_size > 0
    assert preferred_suffix() == ".mp4"
