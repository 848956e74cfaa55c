"""Shared fixtures: the paper's path and reference, and an exact circle reference."""

from __future__ import annotations

import faulthandler
import os
import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings
from hypothesis import strategies as st

from nnpid.controllers.base import Controller
from nnpid.plants.kinematic import KinematicPlant
from nnpid.sim import Run, simulate
from nnpid.trajectory.nurbs import interpolate
from nnpid.trajectory.points import PAPER_POINTS
from nnpid.trajectory.reference import Reference, from_samples
from nnpid.trajectory.timing import paper_timing

# Hypothesis profiles. Both: no deadline (the machine is shared, a wall-clock limit fails at
# random) and the failing example printed as a reproducible blob. "dev", the default, explores
# new examples on every run and replays a failure it found first (.hypothesis/). "ci"
# (HYPOTHESIS_PROFILE=ci in .ci/run, or CI set, as CI services do) is derandomised, without an
# example database: the same examples on every run, so a submission never fails on an unlucky
# draw.
settings.register_profile("dev", deadline=None, print_blob=True)
settings.register_profile("ci", parent=settings.get_profile("dev"), derandomize=True)
settings.load_profile(
    os.environ.get("HYPOTHESIS_PROFILE") or ("ci" if os.environ.get("CI") else "dev")
)


def pytest_configure(config: pytest.Config) -> None:
    """Compile (or load) the simulation engine once, in the main process, before pytest-xdist
    starts its workers: otherwise each worker compiles it at once on a fresh install."""
    if not hasattr(config, "workerinput"):
        from nnpid.engine import warm

        warm()


FINITE = {"allow_nan": False, "allow_infinity": False, "allow_subnormal": False}


def physical(low: float, high: float, tiny: float = 1e-6) -> st.SearchStrategy[float]:
    """Floats a robot can have: finite, no subnormals, magnitudes below `tiny` taken as exactly 0
    (1e-6: a micrometre, a microradian; below that a robot cannot tell a value from 0)."""
    return st.floats(low, high, **FINITE).map(lambda x: 0.0 if abs(x) < tiny else x)


def rate(low: float, high: float) -> st.SearchStrategy[float]:
    """A commanded speed (m/s), turn rate (rad/s) or wheel speed (rad/s): 0, or at least 1e-3
    in magnitude (a wheel encoder's resolution, far above where an ODE solver's step control
    or a float's range gets in the way)."""
    return physical(low, high, tiny=1e-3)


@pytest.fixture(scope="session")
def paper_reference() -> Reference:
    return paper_timing(interpolate(PAPER_POINTS), 0.1, 0.3)


def circle_reference(radius: float = 1.0, speed: float = 0.3, dt: float = 0.1, laps: float = 1.0):
    """Closed-form samples of a counter-clockwise circle centred at the origin."""
    n = int(round(laps * 2 * np.pi * radius / (speed * dt)))
    phi = np.arange(n + 1) * speed * dt / radius
    xy = radius * np.column_stack([np.cos(phi), np.sin(phi)])
    theta = phi + np.pi / 2
    return from_samples(xy, theta, np.full(n + 1, 1 / radius), radius * phi, dt, closed=False)


@pytest.fixture(scope="session")
def circle() -> Reference:
    return circle_reference()


def assert_batch_contract(controller: Controller, ref: Reference, starts: np.ndarray) -> Run:
    """A batch of robots moves exactly as each robot alone, repeatably, mutating no input.

    Returns the batch run (M = len(starts)) for further checks.
    """
    before_ref, before_starts = ref.pose.copy(), starts.copy()
    batch = simulate(controller, KinematicPlant(), ref, initial_pose=starts, n_robots=len(starts))
    np.testing.assert_array_equal(ref.pose, before_ref)
    np.testing.assert_array_equal(starts, before_starts)
    assert np.all(np.isfinite(batch.v)) and np.all(np.isfinite(batch.omega))
    for i in range(len(starts)):
        single = simulate(controller, KinematicPlant(), ref, initial_pose=starts[i])
        np.testing.assert_array_equal(batch.v[i], single.v)
        np.testing.assert_array_equal(batch.pose[i], single.pose)
    again = simulate(controller, KinematicPlant(), ref, initial_pose=starts, n_robots=len(starts))
    np.testing.assert_array_equal(again.omega, batch.omega)
    pose = starts.copy()
    controller.reset(len(starts))
    controller.command(0, pose, ref)
    np.testing.assert_array_equal(pose, before_starts)
    return batch


def assert_gradients_match_central_differences(
    params: Sequence[np.ndarray],
    grads: Sequence[np.ndarray],
    loss: Callable[[tuple[int, ...]], float],
    rtol: float,
    atol: float,
    h: float = 1e-6,
) -> None:
    """Each array of `grads` equals ∂loss/∂p of its array p of `params` by central differences
    (p[idx] moved by ±h in place, then restored; loss(idx) is evaluated after each move)."""
    for p, g in zip(params, grads, strict=True):
        numeric = np.zeros_like(p)
        for idx in np.ndindex(p.shape):
            old = p[idx]
            p[idx] = old + h
            up = loss(idx)
            p[idx] = old - h
            down = loss(idx)
            p[idx] = old
            numeric[idx] = (up - down) / (2 * h)
        np.testing.assert_allclose(g, numeric, rtol=rtol, atol=atol)


CHILD_DEADLINE_S = 120.0  # a safety net against a hung forked child, never a measured duration
_FORKED: dict[int, Path] = {}  # fork_child's children not yet waited for, and their logs


def fork_child(work: Callable[[], int], log: Path) -> int:
    """Fork a child that runs work() with stdout and stderr to `log` and exits with its result;
    its pid. The child never returns into pytest: an exception is printed to `log` and exits 99.
    On SIGUSR1 the child writes every thread's stack to `log` (see wait_child)."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        code = 99
        try:
            stream = log.open("w", buffering=1)
            os.dup2(stream.fileno(), 1)
            os.dup2(stream.fileno(), 2)
            sys.stdout = sys.stderr = stream
            faulthandler.register(signal.SIGUSR1, file=stream, all_threads=True)
            code = work()
        except BaseException:
            traceback.print_exc()
        finally:
            sys.stderr.flush()
            os._exit(code)
    _FORKED[pid] = log
    return pid


def wait_child(pid: int, log: Path | None = None, deadline_s: float = CHILD_DEADLINE_S) -> int:
    """The exit status of forked child `pid` (negative: the signal that killed it). A child still
    running after `deadline_s` is asked for its stacks (SIGUSR1), killed, and the test fails
    with its log: a hung child is a failure, never a hung suite."""
    log = _FORKED.pop(pid, log) if log is None else log
    _FORKED.pop(pid, None)
    deadline = time.monotonic() + deadline_s
    while True:
        done, status = os.waitpid(pid, os.WNOHANG)
        if done:
            return os.waitstatus_to_exitcode(status)
        if time.monotonic() > deadline:
            os.kill(pid, signal.SIGUSR1)
            time.sleep(1.0)
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
            text = log.read_text(errors="replace") if log is not None and log.exists() else ""
            raise AssertionError(f"child {pid} still running after {deadline_s} s; log:\n{text}")
        time.sleep(0.01)


@pytest.fixture(autouse=True)
def _no_forked_child_left() -> Iterator[None]:
    """A test that failed before waiting for its fork_child children: they are killed and
    reaped, never left running past it."""
    yield
    for pid in list(_FORKED):
        del _FORKED[pid]
        try:
            os.kill(pid, signal.SIGKILL)
            os.waitpid(pid, 0)
        except (ProcessLookupError, ChildProcessError):
            pass
