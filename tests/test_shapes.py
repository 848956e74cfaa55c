"""Paths of awkward shape (issue 7 §4): cusps, collinear closed paths, overshooting hairpins."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import pytest

from nnpid.cli import main
from nnpid.config import Config, PathConfig
from nnpid.trajectory.nurbs import interpolate
from nnpid.trajectory.points import PAPER_POINTS
from nnpid.trajectory.timing import paper_timing, profile_timing

COLLINEAR_CLOSED = np.array([[0, 0], [1, 0], [2, 0], [3, 0], [0, 0]], dtype=float)
REVERSING_OPEN = np.array([[0, 0], [2, 0], [1, 0], [3, 0]], dtype=float)
HAIRPIN = np.array([[0, 0], [1.9, 0], [2, 0.02], [1.9, 0.04], [0, 0.04]])  # within 2 m


@pytest.mark.parametrize("points", [COLLINEAR_CLOSED, REVERSING_OPEN], ids=["closed", "open"])
@pytest.mark.parametrize("timing", [paper_timing, profile_timing])
def test_a_path_that_reverses_on_itself_is_refused_naming_where(points, timing) -> None:
    """No kappa = NaN and no 180° heading jump in one step: a ValueError naming the spot, the
    first turning point of x(u) (y = 0 throughout) to within one step of 0.03 m."""
    curve = interpolate(points)
    u = np.linspace(*curve.domain, 100_001)
    dx = curve.derivatives(u, order=1)[1][:, 0]
    turn = curve.point(u[np.flatnonzero(np.sign(dx[1:]) != np.sign(dx[:-1]))[0]])[0]
    with pytest.raises(ValueError, match=r"reverses on itself \(a cusp\) at \((\S+), 0\) m") as e:
        timing(curve)
    assert float(str(e.value).split("at (")[1].split(",")[0]) == pytest.approx(turn, abs=0.031)


def test_a_cusp_is_one_line_naming_the_file(tmp_path: Path, capsys) -> None:
    csv = tmp_path / "line.csv"
    csv.write_text("x,y\n" + "".join(f"{x},{y}\n" for x, y in COLLINEAR_CLOSED))
    assert main(["track", "--points", str(csv), "--controller", "pid_tv", "--out",
                 str(tmp_path / "o")]) == 2  # fmt: skip
    err = capsys.readouterr().err
    assert err.startswith(f"error: {csv}: the path reverses on itself") and err.count("\n") == 1
    assert not (tmp_path / "o").exists()


def test_every_reference_heading_turns_less_than_a_quarter_turn_a_step() -> None:
    """The paper's path passes the cusp check with a wide margin (max turn a step << 90°)."""
    ref = paper_timing(interpolate(PAPER_POINTS))
    assert np.max(np.abs(np.diff(ref.pose[:, 2]))) < 0.2 and np.all(np.isfinite(ref.kappa))


def test_an_overshooting_chord_length_hairpin_gets_a_note(caplog) -> None:
    """A hairpin drawn within 2 m: the chord-length curve is 22.6 m, centripetal 4.01 m."""
    assert interpolate(HAIRPIN).arc_length() == pytest.approx(22.57, abs=0.01)
    assert interpolate(HAIRPIN, parametrization="centripetal").arc_length() < 4.02
    with caplog.at_level(logging.INFO, logger="nnpid"):
        Config().curve(HAIRPIN, warn=True)
        Config().curve(PAPER_POINTS, warn=True)
        Config(path=PathConfig(parametrization="centripetal")).curve(HAIRPIN, warn=True)
    notes = [r.getMessage() for r in caplog.records]
    assert notes == [
        "note: path.parametrization = 'chord': the curve is 22.6 m long, 5.64x its way-points' "
        "polygon (4 m): it overshoots between unevenly spaced points; 'centripetal' gives 4.01 m"
    ]
