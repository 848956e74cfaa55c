"""Top-view animation of a recorded single-robot run, for any plant (it only reads the Run).

Each frame shows the desired path, the trail of the robot so far, its footprint (a body of
diameter L with its two wheels, 2r long, at ±L/2) and heading arrow, and the current desired
point. Frames are drawn on a matplotlib Agg canvas by blitting (the static path and axes are
drawn once) and written as a GIF with Pillow (one fixed palette, so the bytes are a function of
the run alone; Pillow comes with matplotlib) or, when ffmpeg is on PATH, as an H.264 MP4.

    from nnpid.report.animation import animate
    n_frames = animate(run, "run.gif", robot=robot, stride=2)   # ⌈K / 2⌉ frames
"""

from __future__ import annotations

import os
import shutil
import subprocess
from collections.abc import Iterable
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.patches import Circle, Polygon
from PIL import GifImagePlugin, Image

from nnpid.robot import Robot
from nnpid.sim import Run

SIZE_PX = 480  # frames are SIZE_PX x SIZE_PX pixels (even, as H.264 wants)
_DPI = 96
_WHEEL_WIDTH = 0.3  # of the wheel radius, for the drawn wheels only


def _rotate(points: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """Robot-frame points (N, 2) placed at pose (x, y, θ)."""
    c, s = np.cos(pose[2]), np.sin(pose[2])
    placed: np.ndarray = points @ np.array([[c, s], [-s, c]]) + pose[:2]
    return placed


def _outlines(robot: Robot) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Robot-frame outlines of the left wheel, the right wheel and the heading arrow."""
    r, half = robot.wheel_radius, robot.track_width / 2
    w = _WHEEL_WIDTH * r
    wheel = np.array([[-r, -w], [r, -w], [r, w], [-r, w]])
    arrow = half * np.array([[0.0, -0.15], [0.75, -0.15], [0.75, -0.35], [1.2, 0.0],
                             [0.75, 0.35], [0.75, 0.15], [0.0, 0.15]])  # fmt: skip
    return wheel + [0, half], wheel - [0, half], arrow


class _Scene:
    """The figure of one run: static background once, then one blitted frame per sample."""

    def __init__(self, run: Run, robot: Robot, reference_xy: np.ndarray) -> None:
        self.run = run
        self.fig = Figure(figsize=(SIZE_PX / _DPI, SIZE_PX / _DPI), dpi=_DPI)
        self.canvas = FigureCanvasAgg(self.fig)
        ax = self.fig.add_subplot()
        self.ax = ax
        self._layout(reference_xy, robot)
        ax.plot(*reference_xy.T, "--", color="0.55", lw=1.0, label="desired path")
        self.outlines = _outlines(robot)
        self.trail = ax.plot([], [], color="tab:blue", lw=1.2, label="robot", animated=True)[0]
        self.body = Circle((0, 0), robot.track_width / 2, fc="tab:blue", ec="navy", alpha=0.35)
        self.wheels = [Polygon(o, closed=True, fc="0.15") for o in self.outlines[:2]]
        self.arrow = Polygon(self.outlines[2], closed=True, fc="navy")
        self.target = ax.plot([], [], "x", color="tab:red", ms=8, mew=2, animated=True)[0]
        for patch in (self.body, *self.wheels, self.arrow):
            patch.set_animated(True)
            ax.add_patch(patch)
        self.label = ax.text(0.02, 0.97, "", transform=ax.transAxes, va="top", animated=True)
        ax.legend(loc="upper right", fontsize=8)
        self.canvas.draw()
        self.background = self.canvas.copy_from_bbox(self.fig.bbox)

    def _layout(self, reference_xy: np.ndarray, robot: Robot) -> None:
        xy = np.vstack([reference_xy, self.run.pose[:, :2], self.run.pose_d[:, :2]])
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        centre, half = (lo + hi) / 2, (hi - lo).max() / 2 + 0.6 * robot.track_width
        self.ax.set_xlim(centre[0] - half, centre[0] + half)
        self.ax.set_ylim(centre[1] - half, centre[1] + half)
        self.ax.set_aspect("equal")
        self.ax.set_xlabel("x [m]")
        self.ax.set_ylabel("y [m]")
        self.ax.set_title(self.run.name)
        self.ax.grid(True, lw=0.4, alpha=0.5)
        self.fig.tight_layout()

    def render(self, k: int) -> np.ndarray:
        """The RGB frame (SIZE_PX, SIZE_PX, 3) of sample k."""
        pose = self.run.pose[k]
        self.trail.set_data(self.run.pose[: k + 1, 0], self.run.pose[: k + 1, 1])
        self.body.set_center((pose[0], pose[1]))
        for patch, outline in zip((*self.wheels, self.arrow), self.outlines, strict=True):
            patch.set_xy(_rotate(outline, pose))
        self.target.set_data([self.run.pose_d[k, 0]], [self.run.pose_d[k, 1]])
        self.label.set_text(f"t = {self.run.t[k]:.1f} s   k = {k}")  # k: every frame differs
        self.canvas.restore_region(self.background)
        for artist in (self.trail, self.body, *self.wheels, self.arrow, self.target, self.label):
            self.ax.draw_artist(artist)
        return np.asarray(self.canvas.buffer_rgba())[..., :3].copy()


def _changed(previous: np.ndarray, current: np.ndarray) -> tuple[int, int, int, int]:
    """The bounding box (left, top, right, bottom) of the pixels that differ (at least 1 px)."""
    rows = np.flatnonzero((previous != current).any(axis=1))
    cols = np.flatnonzero((previous != current).any(axis=0))
    if len(rows) == 0:
        return (0, 0, 1, 1)
    return (int(cols[0]), int(rows[0]), int(cols[-1]) + 1, int(rows[-1]) + 1)


def _write_gif(frames: Iterable[np.ndarray], last: np.ndarray, path: Path, fps: int) -> None:
    """Stream the frames into a looping GIF, each stored as its change from the one before.

    One palette serves every frame (taken from the last, where every artist is drawn), so
    frames are compared and cropped on their palette indices and memory stays one frame.
    """
    palette = Image.fromarray(last).quantize(colors=255, method=Image.Quantize.MEDIANCUT)
    duration = round(1000 / fps)
    previous: np.ndarray | None = None
    with open(path, "wb") as fp:
        for rgb in frames:
            image = Image.fromarray(rgb).quantize(palette=palette, dither=Image.Dither.NONE)
            indices = np.asarray(image)
            if previous is None:
                header, _ = GifImagePlugin.getheader(image, info={"loop": 0, "duration": duration})
                fp.write(b"".join(header))
                box = (0, 0, *image.size)
            else:
                box = _changed(previous, indices)
            crop = image.crop(box)
            fp.write(b"".join(GifImagePlugin.getdata(crop, offset=box[:2], duration=duration)))
            previous = indices
        fp.write(b";")  # trailer


def _write_mp4(frames: Iterable[np.ndarray], path: Path, fps: int, ffmpeg: str) -> None:
    command = [
        ffmpeg, "-loglevel", "error", "-y", "-f", "rawvideo", "-pix_fmt", "rgb24",
        "-s", f"{SIZE_PX}x{SIZE_PX}", "-r", str(fps), "-i", "-",
        "-c:v", "libx264", "-pix_fmt", "yuv420p", "-f", "mp4", str(path),
    ]  # fmt: skip
    with subprocess.Popen(command, stdin=subprocess.PIPE, stderr=subprocess.PIPE) as proc:
        assert proc.stdin is not None
        for frame in frames:
            proc.stdin.write(frame.tobytes())
        _, err = proc.communicate()
    if proc.returncode != 0:
        raise RuntimeError(f"ffmpeg failed writing {path}: {err.decode(errors='replace').strip()}")


def frame_count(n_samples: int, stride: int = 1) -> int:
    """Frames of an animation of `n_samples` samples: samples 0, stride, 2·stride, … < n_samples,
    i.e. ⌈n_samples / stride⌉ = (n_samples − 1) // stride + 1."""
    return -(-n_samples // stride)


def preferred_suffix() -> str:
    """The animation format to use: ".mp4" if ffmpeg is on PATH, else ".gif" (Pillow only)."""
    return ".mp4" if shutil.which("ffmpeg") is not None else ".gif"


def animate(
    run: Run,
    out_path: str | Path,
    *,
    robot: Robot | None = None,
    path_xy: np.ndarray | None = None,
    fps: int = 10,
    stride: int = 1,
) -> int:
    """Write a top-view animation of `run` (one robot) to `out_path` (.gif, or .mp4 with ffmpeg).

    Each frame shows the desired path, the trail so far, the robot's footprint (`robot`: wheels
    of radius r at ±L/2) and heading, and the desired point of that sample. One frame per
    `stride` samples from the first: :func:`frame_count` = ⌈K / stride⌉ frames for K samples,
    shown at `fps` frames per second (with Δt = 0.1 s, fps = 10 and stride = 1 play in real
    time; a GIF stores delays in 10 ms units, so 1000 / fps is rounded to them).
    path_xy: (N, 2) desired path to draw (default: the run's desired positions).
    The poses drawn are the run's recorded (true) poses; nothing is re-simulated. The file
    appears only when complete. Returns the number of frames written.
    Raises ValueError for a batch run, a suffix other than .gif/.mp4, an .mp4 without ffmpeg,
    or fps, stride < 1.
    """
    out_path = Path(out_path)
    suffix = out_path.suffix.lower()
    if suffix not in (".gif", ".mp4"):
        raise ValueError(f"animation path must end with .gif or .mp4, got {out_path.name!r}")
    if run.pose.ndim != 2:
        raise ValueError("animate needs a single-robot run; pick one with run.robot(i)")
    for name, value in (("fps", fps), ("stride", stride)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"animation {name} must be an integer >= 1, got {value!r}")
    ffmpeg = shutil.which("ffmpeg")
    if suffix == ".mp4" and ffmpeg is None:
        raise ValueError("writing an MP4 needs ffmpeg on PATH; install it or write a .gif")
    xy = run.pose_d[:, :2] if path_xy is None else np.asarray(path_xy, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2 or len(xy) == 0:
        raise ValueError(f"path_xy must be an (N, 2) array of points, got shape {xy.shape}")
    scene = _Scene(run, robot or Robot(), xy)
    samples = range(0, len(run.t), stride)
    frames = (scene.render(k) for k in samples)
    partial = out_path.with_name(f".{out_path.name}.partial")
    try:
        if ffmpeg is not None and suffix == ".mp4":
            _write_mp4(frames, partial, fps, ffmpeg)
        else:
            _write_gif(frames, scene.render(samples[-1]), partial, fps)
        os.replace(partial, out_path)
    finally:
        partial.unlink(missing_ok=True)
    return len(samples)
