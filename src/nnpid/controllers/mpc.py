"""Linear time-varying model predictive control (LTV-MPC) on the linearised error model of eq. (5).

The model is the one PID-TV is designed on (docs/pid_tv.md): with u = (V_d - V, Ω_d - Ω), eq. (5)
linearised around the desired motion reads

    ė_x =  Ω_d e_y + u_1,    ė_y = -Ω_d e_x + V_d e_θ,    ė_θ = u_2,

in the robot-frame error e = (e_x, e_y, e_θ) of eq. (4). It is discretised exactly for the zero-
order hold at each future sample's feedforward (V_d,j, Ω_d,j), e_{j+1} = A_j e_j + B_j u_j + c_j,
where c_j is the robot-frame error the exact step of eq. (2) leaves when it drives the feedforward
from q_d,j (the reference's third-order mismatch, docs/reference.md): the controller previews the
reference's future samples and feedforward, as MPC may. This is the LTV-MPC of Kühne, Lages and
da Silva (2004, "Model predictive control of a mobile robot using linearization") and Klančar and
Škrjanc (2007, "Tracking-error model-based predictive control for mobile robots in real time"),
with an input-rate penalty and rate constraints on the absolute commands.

One QP per step and robot, in sparse form (states and inputs both variables), solved by OSQP:

    min  Σ_{j=1}^{N-1} e_jᵀ Q e_j + e_Nᵀ (w Q) e_N + Σ_{j=0}^{N-1} u_jᵀ R u_j + Δu_jᵀ R_Δ Δu_j
    s.t. e_0 = e(k),   e_{j+1} = A_j e_j + B_j u_j + c_j,
         v_min <= V_d,j - u_1,j <= v_max,          |Ω_d,j - u_2,j| <= ω_max,
         |ΔV_j| <= a_max Δt,   |ΔΩ_j| <= α_max Δt   (ΔV_0 = V_0 - V applied at k - 1),

with Δu_0 = u_0 - u applied at k - 1. The QP is always feasible (holding the last command meets
every constraint), so a failure is numerical: OSQP stopping at max_iter without an approximate
solution, raising, returning a non-finite solution, or a non-finite measured pose. The robot then
gets, in this order (telemetry ``fallback``): the last good plan shifted by the steps since it was
solved (for up to N - 1 steps), PID-TV's proportional law at the current error, or — for a
non-finite pose — its last command held; ``solver_failed`` is set and its next solve starts cold.
Every command, the QP's or a fallback's, is projected onto the bounds and rate limits, so they
hold exactly whatever the solver did.

Speed: A_j, B_j, c_j and the bounds depend on the reference only, so they are computed once per
reference (:class:`_ReferenceModel`). The robots of a batch are split among a few OSQP problems
(:class:`_Problem`, one per thread; one in a pool worker): per step each problem's constraint
matrix is updated (one KKT factorisation per problem), and per robot only q, l, u are updated and
the solver is warm-started from that robot's own last solution, shifted by one step. The threads
run at once: OSQP's solve releases the GIL. Two details keep a robot's solve independent of the
other robots' and of the problem it is solved on, so that a robot of a batch and the same robot
alone get bit-identical commands whatever the number of threads: q is zero while OSQP re-scales
the data after the matrix update (its cost scaling depends on q), and OSQP's adaptive ρ is
restored to its initial value after a solve that changed it. OSQP is called through its
extension module with the calls its Python wrapper makes (the wrapper's own Python cost more than
the solve) and imported on the first solve, not with this module. docs/baselines.md gives the
defaults, measurements and timings.
"""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import contextmanager
from typing import TYPE_CHECKING, Annotated, Any

import numpy as np
from pydantic import Field
from pydantic.dataclasses import dataclass

from nnpid.controllers.pid_tv import PidTvGains
from nnpid.errors import global_error, robot_frame_error, to_robot_frame
from nnpid.parallel import available_cores, in_worker
from nnpid.robot import unicycle_step
from nnpid.trajectory.reference import Reference
from nnpid.validation import STRICT, Count, NonNegative2, NonNegative3, Positive

if TYPE_CHECKING:
    import scipy.sparse as sp

# Structural non-zeros of A_j and B_j: (row, column) pairs, fixed whatever (V_d, Ω_d).
A_PATTERN = ((0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2), (2, 2))
B_PATTERN = ((0, 0), (0, 1), (1, 0), (1, 1), (2, 1))
_A_ROWS, _A_COLS = (list(c) for c in zip(*A_PATTERN, strict=True))
_B_ROWS, _B_COLS = (list(c) for c in zip(*B_PATTERN, strict=True))

# Values of telemetry["fallback"]: which law produced the command of a robot.
FALLBACK_NONE = 0  # the QP's solution
FALLBACK_PLAN = 1  # the last good plan, shifted
FALLBACK_PID = 2  # PID-TV's proportional law (no plan left)
FALLBACK_HOLD = 3  # the measured pose was not finite: the last command held


@dataclass(frozen=True, config=STRICT)
class MpcParams:
    """Parameters of :class:`LtvMpc` (defaults and reasons: docs/baselines.md).

    horizon: N, the number of predicted steps.  q: diagonal of Q on (e_x, e_y, e_θ) in 1/m², 1/m²,
    1/rad².  r: diagonal of R on (u_1, u_2).  r_delta: diagonal of R_Δ on the input steps.
    terminal_weight: w, the terminal cost is w Q.  v_min, v_max: bounds on V in m/s.
    omega_max: bound on |Ω| in rad/s.  accel_max: a_max in m/s².  angular_accel_max: α_max in
    rad/s².  eps_abs, eps_rel, max_iter, check_termination: OSQP's tolerances, iteration limit and
    the interval (in iterations) at which it checks them.  rho: OSQP's initial ADMM step ρ (restored
    before every solve; 0.5 needs the fewest iterations under disturbances, docs/baselines.md).
    """

    horizon: Annotated[int, Field(ge=1, le=100)] = 15
    q: NonNegative3 = (100.0, 100.0, 1.0)
    r: tuple[Positive, Positive] = (1.0, 0.1)  # positive: a strictly convex QP
    r_delta: NonNegative2 = (10.0, 10.0)
    terminal_weight: Positive = 10.0
    v_min: float = 0.0
    v_max: Positive = 0.5
    omega_max: Positive = 2.0
    accel_max: Positive = 1.0
    angular_accel_max: Positive = 3.2
    eps_abs: Positive = 1e-5
    eps_rel: Positive = 1e-5
    max_iter: Count = 4000
    check_termination: Count = 10
    rho: Positive = 0.5

    def __post_init__(self) -> None:
        if self.v_min >= self.v_max:
            raise ValueError(f"v_min: got {self.v_min!r}; expected below v_max = {self.v_max!r}")


def error_model(v_d: np.ndarray, omega_d: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """(A_j, B_j) of shapes (N, 3, 3), (N, 3, 2): the linearised eq. (5) under zero-order hold.

    Exact discretisation at each (V_d,j, Ω_d,j): A = exp(A_c Δt), B = ∫_0^Δt exp(A_c τ) dτ B_c;
    every ratio is written so that it is smooth through Ω_d -> 0.
    """
    v_d, omega_d = np.asarray(v_d, dtype=float), np.asarray(omega_d, dtype=float)
    x = omega_d * dt
    c, s = np.cos(x), np.sin(x)
    sin_w = dt * np.sinc(x / np.pi)  # sin(x) / Ω
    vers_w = dt * np.sin(x / 2) * np.sinc(x / (2 * np.pi))  # (1 - cos x) / Ω
    vers_w2 = 0.5 * dt**2 * np.sinc(x / (2 * np.pi)) ** 2  # (1 - cos x) / Ω²
    small = np.abs(x) < 1e-2
    x_safe = np.where(small, 1.0, x)
    sin_rest = np.where(small, x / 6 - x**3 / 120, (x_safe - np.sin(x_safe)) / x_safe**2)
    a = np.zeros((len(x), 3, 3))
    a[:, 0, 0], a[:, 0, 1], a[:, 0, 2] = c, s, v_d * vers_w
    a[:, 1, 0], a[:, 1, 1], a[:, 1, 2] = -s, c, v_d * sin_w
    a[:, 2, 2] = 1.0
    b = np.zeros((len(x), 3, 2))
    b[:, 0, 0], b[:, 0, 1] = sin_w, v_d * dt**2 * sin_rest
    b[:, 1, 0], b[:, 1, 1] = -vers_w, v_d * vers_w2
    b[:, 2, 1] = dt
    return a, b


def reference_residual(
    pose_d: np.ndarray, v_d: np.ndarray, omega_d: np.ndarray, dt: float
) -> np.ndarray:
    """c_j (N, 3): the robot-frame error after the exact step of (V_d,j, Ω_d,j) from q_d,j.

    pose_d has N + 1 rows; a robot that tracks perfectly up to j is at e_{j+1} = c_j.
    """
    reached = unicycle_step(pose_d[:-1], v_d, omega_d, dt)
    return to_robot_frame(global_error(pose_d[1:], reached), reached[:, 2])


def model_values(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N, 12): the structural entries of -A_j, then of -B_j, as they enter the dynamics rows."""
    return np.concatenate([-a[:, _A_ROWS, _A_COLS], -b[:, _B_ROWS, _B_COLS]], axis=1)


class _Layout:
    """Index bookkeeping of the sparse QP for horizon N; variables x = (e_0..e_N, u_0..u_{N-1})."""

    def __init__(self, params: MpcParams) -> None:
        n = params.horizon
        self.n = n
        self.n_e = 3 * (n + 1)
        self.n_x = self.n_e + 2 * n
        self.row_bounds = self.n_e  # rows: e_0 (3), dynamics (3N), bounds (2N), rates (2N)
        self.row_rates = self.n_e + 2 * n
        self.n_rows = self.row_rates + 2 * n
        self.params = params
        rows, cols, fixed = self._fixed_entries()
        j = np.arange(n)
        a_rows = [3 + 3 * j + r for r, _ in A_PATTERN]
        a_cols = [3 * j + c for _, c in A_PATTERN]
        b_rows = [3 + 3 * j + r for r, _ in B_PATTERN]
        b_cols = [self.n_e + 2 * j + c for _, c in B_PATTERN]
        rows = np.concatenate([rows, np.ravel(a_rows, order="F"), np.ravel(b_rows, order="F")])
        cols = np.concatenate([cols, np.ravel(a_cols, order="F"), np.ravel(b_cols, order="F")])
        # Entries: the fixed ones, then -A_j's and -B_j's, stage by stage (:func:`model_values`).
        order = np.lexsort((rows, cols))  # CSC slot -> entry: by column, then row
        self.indices = rows[order]
        self.indptr = np.searchsorted(cols[order], np.arange(self.n_x + 1))
        n_a = len(A_PATTERN)
        model = order - len(fixed)  # which (stage, entry of model_values) fills each slot
        is_a = (model >= 0) & (model < n_a * n)
        is_b = model >= n_a * n
        self.model_slots = np.flatnonzero(is_a | is_b)
        b_model = model - n_a * n
        stage = np.where(is_a, model // n_a, b_model // len(B_PATTERN))
        entry = np.where(is_a, model % n_a, n_a + b_model % len(B_PATTERN))
        width = n_a + len(B_PATTERN)
        self.model_index = (width * stage + entry)[self.model_slots]  # into (N, 12), flattened
        self.template = np.zeros(len(order))  # the fixed values in their slots
        self.template[~(is_a | is_b)] = fixed[order[~(is_a | is_b)]]
        # Warm start shifted by one step: stage j takes stage j + 1's values, the last is kept.
        stages = [(0, 3, n + 1), (self.n_e, 2, n)]  # (first index, width, stages) in x
        self.shift_x = self._shift(self.n_x, stages)
        rows_y = [(0, 3, n + 1), (self.row_bounds, 2, n), (self.row_rates, 2, n)]
        self.shift_y = self._shift(self.n_rows, rows_y)
        self.n_xy = self.n_x + self.n_rows  # a robot's solution (x, y) in one row
        self.shift_xy = np.concatenate([self.shift_x, self.n_x + self.shift_y])

    @staticmethod
    def _shift(size: int, blocks: list[tuple[int, int, int]]) -> np.ndarray:
        index = np.arange(size)
        for first, width, stages in blocks:
            source = np.minimum(np.arange(stages) + 1, stages - 1)
            index[first : first + width * stages] = (
                first + width * source[:, None] + np.arange(width)
            ).ravel()
        return index

    def hessian(self) -> sp.csc_matrix:
        """Upper triangle of P in ½ xᵀ P x (constant: the weights never change)."""
        import scipy.sparse as sp  # with OSQP, on the first solve (as for the matrix below)

        p, n = self.params, self.n
        q, r, rd = np.asarray(p.q), np.asarray(p.r), np.asarray(p.r_delta)
        e_diag = np.concatenate([np.zeros(3), np.tile(q, n - 1), p.terminal_weight * q])
        second = np.tile(rd, n)
        second[: 2 * (n - 1)] += np.tile(rd, n - 1)  # u_j is in Δu_j and Δu_{j+1}
        u_diag = np.tile(r, n) + second
        diag = 2 * np.concatenate([e_diag, u_diag])
        off = -2 * np.tile(rd, n - 1)  # between u_{j-1,i} and u_{j,i}
        idx = self.n_e + np.arange(2 * (n - 1))
        upper = sp.coo_matrix((off, (idx, idx + 2)), shape=(self.n_x, self.n_x))
        return sp.csc_matrix(sp.diags(diag) + upper)

    def _fixed_entries(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The ±1 entries of the constraint matrix: e_0, e_{j+1}, the bounds and the rates."""
        n, ne = self.n, self.n_e
        nu = np.arange(2 * n)
        diff = np.arange(2, 2 * n)
        rows = np.concatenate([np.arange(ne), self.row_bounds + nu, self.row_rates + nu,
                               self.row_rates + diff])  # fmt: skip
        cols = np.concatenate([np.arange(ne), ne + nu, ne + nu, ne + diff - 2])
        values = np.concatenate([np.ones(ne + 4 * n), -np.ones(2 * n - 2)])
        return rows, cols, values

    def values_from(self, model: np.ndarray) -> np.ndarray:
        """Values of the constraint matrix in CSC order for the (N, 12) :func:`model_values`."""
        values = self.template.copy()
        values[self.model_slots] = model.ravel()[self.model_index]
        return values

    def matrix_values(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Values of the constraint matrix in CSC order for the models (A_j, B_j)."""
        return self.values_from(model_values(a, b))

    def matrix(self, values: np.ndarray) -> sp.csc_matrix:
        import scipy.sparse as sp

        return sp.csc_matrix((values, self.indices, self.indptr), shape=(self.n_rows, self.n_x))


class _ReferenceModel:
    """Everything of the QP that depends on the reference only, for each of its samples.

    Rows are the K samples, then N - 1 copies of the last (past the end the last feedforward is
    held and the path extended by it), so that the horizon of step k is rows k..k + N - 1.
    values: (·, 12) of :func:`model_values`; residual: (·, 3) c_j, zero from the last sample on;
    lower, upper: (·, 2) the bounds on u_j from those on (V, Ω); rate_lower, rate_upper: (·, 2)
    the bounds on Δu_{j+1} (the rate limits about the feedforward's change from sample j to
    j + 1, zero from the last sample on).
    """

    def __init__(self, ref: Reference, params: MpcParams, step: np.ndarray) -> None:
        self.ref = ref  # held, so that `is` identifies the reference this model was built for
        self.last = ref.n_samples - 1
        v_d, omega_d = ref.v, ref.omega
        residual = np.zeros((ref.n_samples, 3))
        residual[:-1] = reference_residual(ref.pose, v_d[:-1], omega_d[:-1], ref.dt)
        ff = np.column_stack([v_d, omega_d])
        change = np.zeros_like(ff)
        change[:-1] = ff[1:] - ff[:-1]
        padded = np.minimum(np.arange(ref.n_samples + params.horizon - 1), self.last)
        self.values = model_values(*error_model(v_d, omega_d, ref.dt))[padded]
        self.flat_values = self.values.ravel()
        self.residual = residual[padded]
        self.lower = np.column_stack([v_d - params.v_max, omega_d - params.omega_max])[padded]
        self.upper = np.column_stack([v_d - params.v_min, omega_d + params.omega_max])[padded]
        self.rate_lower, self.rate_upper = (change - step)[padded], (change + step)[padded]


class _Problem:
    """One OSQP problem of the QP (one KKT factorisation), called through OSQP's extension module.

    osqp.OSQP's wrapper costs more Python per call than the solve of this small QP (it looks up
    OSQP's constants and copies the solver's info on every call); this makes the calls the
    wrapper makes, so the numbers are the wrapper's. Set up with step 0's rows
    (:meth:`LtvMpc._step_rows`), the robot's rows zero. Every array handed to OSQP is
    C-contiguous float64 (see :meth:`solve`).
    """

    def __init__(self, layout: _Layout, ax: np.ndarray, rows: tuple[np.ndarray, ...]) -> None:
        from osqp import ext_builtin as ext  # 0.3 s with scipy.sparse: on the first solve only

        p = layout.params
        self._layout = layout
        settings = ext.OSQPSettings()
        ext.osqp_set_default_settings(settings)
        chosen = {"verbose": False, "eps_abs": p.eps_abs, "eps_rel": p.eps_rel,
                  "max_iter": p.max_iter, "check_termination": p.check_termination, "rho": p.rho,
                  "warm_starting": True, "polishing": False}  # fmt: skip
        for name, value in chosen.items():  # what osqp.OSQP.setup(**chosen) sets
            setattr(settings, name, value)
        self._lower, self._upper = np.zeros(layout.n_rows), np.zeros(layout.n_rows)
        self._set_rows(rows)
        self._q = np.zeros(layout.n_x)
        self._solver: Any = ext.OSQPSolver(
            ext.CSC(layout.hessian()), self._q, ext.CSC(layout.matrix(ax)),
            self._lower, self._upper, layout.n_rows, layout.n_x, settings,
        )  # fmt: skip
        self._solver.update_rho(p.rho)  # as osqp.OSQP.setup does
        self._refused = False  # whether OSQP refused this step's matrices (set_step)
        self._rho = float(settings.rho)
        # Statuses whose solution is used. SOLVED_INACCURATE: max_iter was reached with every
        # residual within 10 eps; the solution is projected onto the limits like any other.
        self.usable = (int(ext.OSQP_SOLVED.value), int(ext.OSQP_SOLVED_INACCURATE.value))
        self.interrupted = int(ext.OSQP_SIGINT.value)  # a SIGINT OSQP's listener caught

    def _set_rows(self, rows: tuple[np.ndarray, ...]) -> None:
        lay = self._layout
        residual, lower, upper, rate_lower, rate_upper = rows
        self._lower[3 : lay.n_e] = self._upper[3 : lay.n_e] = residual
        self._lower[lay.row_bounds : lay.row_rates] = lower
        self._upper[lay.row_bounds : lay.row_rates] = upper
        self._lower[lay.row_rates + 2 :] = rate_lower
        self._upper[lay.row_rates + 2 :] = rate_upper

    def set_step(self, ax: np.ndarray, rows: tuple[np.ndarray, ...]) -> None:
        """This step's constraint values (q = 0 while OSQP re-scales: the same for every robot)
        and the rows of l, u the robots share."""
        self._q[:] = 0.0
        refused = self._solver.update_data_vec(q=self._q, l=None, u=None)
        refused = self._solver.update_data_mat(P_x=None, P_i=None, A_x=ax, A_i=None) or refused
        self._refused = bool(refused)  # OSQP returns its exit flag: this step's robots fall back
        self._set_rows(rows)

    def solve(self, e: np.ndarray, rate_lower: np.ndarray, rate_upper: np.ndarray,
              grad: np.ndarray, start: np.ndarray, out: np.ndarray) -> tuple[int, int]:  # fmt: skip
        """(status, iterations) of a robot at error e, warm-started from start = (x0, y0); its
        solution (x, y) is written to out.

        rate_lower, rate_upper: l, u of its first rate row; grad: q's entries on u_0. Raises
        what OSQP raises, and ValueError where OSQP refused an update (its exit flag: the solve
        would run on the last robot's data); ρ is restored if the solve adapted it.
        """
        lay, solver = self._layout, self._solver
        self._lower[:3] = self._upper[:3] = e
        self._lower[lay.row_rates : lay.row_rates + 2] = rate_lower
        self._upper[lay.row_rates : lay.row_rates + 2] = rate_upper
        self._q[lay.n_e : lay.n_e + 2] = grad
        refused = solver.update_data_vec(q=self._q, l=self._lower, u=self._upper)
        # C-contiguous: a strided array reaches osqp 1.1.3's solver as garbage (measured: wrong
        # warm starts; the bindings' converted copy does not outlive their call)
        start = np.ascontiguousarray(start)
        refused = solver.warm_start(start[: lay.n_x], start[lay.n_x :]) or refused
        if refused or self._refused:  # a solve on the last robot's data: not this one's
            raise ValueError(f"OSQP refused this robot's data (exit flag {refused})")
        solver.solve()
        info = solver.info
        status, iterations = int(info.status_val), int(info.iter)
        if info.rho_updates:  # the next robot starts from the same ρ as this one
            solver.update_rho(self._rho)
        solution = solver.solution
        out[: lay.n_x], out[lay.n_x :] = solution.x, solution.y
        return status, iterations


@contextmanager
def _python_sigint(caught: Callable[[], bool]) -> Iterator[None]:
    """Around a batch's solves, in the main thread: SIGINT blocked (the pool's threads block it
    for good, _block_sigint), then Python's handler put back and SIGINT unblocked, so that one
    that came meanwhile reaches Python at the end of the step; and raised if OSQP caught one
    anyway (caught(): a thread of someone else's took it). OSQP's solve installs a listener of
    its own and puts back the handler it found, kept in one global: two solves at once in
    threads left its listener installed for good (Ctrl-C then reached nothing), a SIGINT during
    a solve only ended that solve (status OSQP_SIGINT), and one between two solves could be
    cleared by the next."""
    main = threading.current_thread() is threading.main_thread()
    handler = signal.getsignal(signal.SIGINT) if main else None
    mask = signal.pthread_sigmask(signal.SIG_BLOCK, _SIGINT) if main else None
    try:
        yield
    finally:
        if handler is not None and signal.getsignal(signal.SIGINT) is handler:  # not changed
            signal.signal(signal.SIGINT, handler)  # by a handler meanwhile (interrupts.py's)
        if mask is not None:
            signal.pthread_sigmask(signal.SIG_SETMASK, mask)
    if handler is not None and caught():
        signal.raise_signal(signal.SIGINT)


_SIGINT = {signal.SIGINT}


def _block_sigint() -> None:
    """A pool thread's initializer: SIGINT is the main thread's (_python_sigint)."""
    signal.pthread_sigmask(signal.SIG_BLOCK, _SIGINT)


class LtvMpc:
    """LTV-MPC trajectory tracker: the batch's robots on a few OSQP problems, warm-started per
    robot, in threads.

    threads: how many problems (and threads) a batch is split among, at most M; None: 1 in a
    pool worker (nnpid.parallel.in_worker), else the available cores. The commands do not
    depend on it. Telemetry, each of shape (M,): ``solver_failed`` (bool: the QP's solution was
    not used), ``fallback`` (int: FALLBACK_NONE, _PLAN, _PID or _HOLD), ``solver_status`` (OSQP's
    status_val; 0 if OSQP was not called or raised), ``iterations`` (OSQP's), ``solve_time_us``
    (wall time of the robot's update, warm start and solve).
    """

    name = "mpc"

    def __init__(self, params: MpcParams | None = None, *, threads: int | None = None) -> None:
        if threads is not None and (isinstance(threads, bool) or not isinstance(threads, int)
                                    or threads < 1):  # fmt: skip
            raise ValueError(f"threads: got {threads!r}; expected an integer >= 1 or None")
        self.params = params or MpcParams()
        self.threads = threads
        self._layout = _Layout(self.params)
        self._fallback = PidTvGains()
        self._grad_scale = -2 * np.asarray(self.params.r_delta)  # q on u_0 per unit of Δu_0
        p = self.params
        self._bounds = (np.array([p.v_min, -p.omega_max]), np.array([p.v_max, p.omega_max]))
        self._model: _ReferenceModel | None = None
        self._step_dt, self._step = np.nan, np.full(2, np.nan)
        self._pool: ThreadPoolExecutor | None = None  # threads for a batch, grown as needed
        self._pool_threads, self._pool_pid = 1, os.getpid()
        self.reset()

    def reset(
        self, n_robots: int = 1, *, seed: int | None = None, keep_learned: bool = False
    ) -> None:
        """Forget the solvers (set up again on the next command), plans and last commands."""
        horizon, lay = self.params.horizon, self._layout
        wanted = self.threads or (1 if in_worker() else available_cores())
        self._n_threads = max(1, min(wanted, n_robots))
        self._forget_a_forked_pool()
        if self._n_threads > self._pool_threads:
            if self._pool is not None:
                self._pool.shutdown(wait=False)
            self._pool = ThreadPoolExecutor(self._n_threads, thread_name_prefix="nnpid-mpc",
                                            initializer=_block_sigint)  # fmt: skip
            self._pool_threads = self._n_threads
        self._problems: list[_Problem] = []
        self._last_cmd = np.zeros((n_robots, 2))  # applied (V, Ω) at k - 1
        self._last_u = np.zeros((n_robots, 2))  # applied (u_1, u_2) at k - 1
        self._started = False
        self._plans = np.zeros((n_robots, horizon, 2))
        self._plan_age = np.full(n_robots, horizon)  # age >= horizon: no plan left to shift
        self._warm_xy = np.zeros((n_robots, lay.n_xy))  # each robot's last (x, y), unshifted
        self._warm = np.zeros(n_robots, dtype=bool)
        self._usable = np.zeros(n_robots, dtype=bool)  # OSQP's status allows the solution
        self._failed = np.zeros(n_robots, dtype=bool)
        self._source = np.zeros(n_robots, dtype=np.int8)
        self._status = np.zeros(n_robots, dtype=np.int64)
        self._iterations = np.zeros(n_robots, dtype=np.int64)
        self._solve_us = np.zeros(n_robots)

    def _forget_a_forked_pool(self) -> None:
        """In a forked child the pool's threads are the parent's (using it would wait forever):
        the child solves on this thread until its next reset makes it a pool of its own."""
        if self._pool_pid != os.getpid():
            self._pool, self._pool_threads, self._pool_pid = None, 1, os.getpid()

    def command(self, k: int, pose: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        ff = np.array([ref.v[k], ref.omega[k]])
        pose = np.asarray(pose, dtype=float)
        valid = np.isfinite(pose).all(axis=1)
        e = robot_frame_error(ref.pose[k], np.where(valid[:, None], pose, ref.pose[k]))
        if not self._started:  # before its first command the robot drives the feedforward
            self._last_cmd = self._clip(np.tile(ff, (len(e), 1)), None, ref.dt)
            self._last_u = ff - self._last_cmd
        u = self._inputs(self._solve_all(k, ref, e, ff, valid), e, ff, valid)
        cmd = self._clip(ff - u, self._last_cmd, ref.dt)
        self._last_cmd, self._last_u = cmd, ff - cmd
        return cmd[:, 0].copy(), cmd[:, 1].copy()

    def telemetry(self) -> dict[str, np.ndarray]:
        return {
            "solver_failed": self._failed.copy(),
            "fallback": self._source.copy(),
            "solver_status": self._status.copy(),
            "iterations": self._iterations.copy(),
            "solve_time_us": self._solve_us.copy(),
        }

    def _step_rows(self, k: int, ref: Reference) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """A's values and the l, u of every row but e_0 and the first rate row, over the horizon.

        Past the end of the reference its last feedforward is held (and the path extended by it).
        """
        lay = self._layout
        if self._model is None or self._model.ref is not ref:
            self._model = _ReferenceModel(ref, self.params, self._rate_step(ref.dt))
        model = self._model
        k = min(k, model.last)  # from the last sample on, every stage is the last sample
        horizon = slice(k, k + lay.n)
        ax = lay.template.copy()
        ax[lay.model_slots] = model.flat_values[lay.model_index + 12 * k]
        rows = (model.residual[horizon].ravel(), model.lower[horizon].ravel(),
                model.upper[horizon].ravel(), model.rate_lower[k : k + lay.n - 1].ravel(),
                model.rate_upper[k : k + lay.n - 1].ravel())  # fmt: skip
        return ax, rows

    def _solve_all(
        self, k: int, ref: Reference, e: np.ndarray, ff: np.ndarray, valid: np.ndarray
    ) -> np.ndarray:
        """Every valid robot's QP, on the batch's problems (in threads); (x, y) of each robot in
        a row, NaN where OSQP was not called or raised. Sets the status, iterations, solve times
        and whether the status allows the solution."""
        lay, m = self._layout, len(e)
        ax, rows = self._step_rows(k, ref)
        first = not self._problems
        if first:
            self._problems = [_Problem(lay, ax, rows) for _ in range(self._n_threads)]
        self._started = True
        step = self._rate_step(ref.dt)
        held = ff - self._last_cmd
        rate_lower, rate_upper = held - step, held + step  # the first rate row
        grads = self._grad_scale * self._last_u
        starts = np.take(self._warm_xy, lay.shift_xy, axis=1)
        if not self._warm.all():
            starts[~self._warm] = 0.0  # a cold start
        xy = np.full((m, lay.n_xy), np.nan)
        if not valid.all():  # robots not handed to OSQP
            self._status[~valid] = self._iterations[~valid] = 0
            self._solve_us[~valid], self._usable[~valid] = 0.0, False
        usable = self._problems[0].usable

        def solve(problem: _Problem, robots: np.ndarray) -> None:
            if not first:
                problem.set_step(ax, rows)
            for i in robots:
                begin = time.perf_counter()
                try:
                    status, self._iterations[i] = problem.solve(
                        e[i], rate_lower[i], rate_upper[i], grads[i], starts[i], xy[i]
                    )
                except (ValueError, RuntimeError, TypeError):  # the robot falls back
                    status = self._iterations[i] = 0
                    xy[i] = np.nan
                self._status[i], self._usable[i] = status, status in usable
                self._solve_us[i] = 1e6 * (time.perf_counter() - begin)

        robots, n = np.flatnonzero(valid), len(self._problems)
        self._forget_a_forked_pool()
        with _python_sigint(lambda: bool(np.any(self._status == self._problems[0].interrupted))):
            if self._pool is None or n == 1:
                solve(self._problems[0], robots)
            else:  # contiguous chunks, one per problem (and thread)
                bounds = [len(robots) * t // n for t in range(n + 1)]
                chunks = [robots[a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
                list(self._pool.map(solve, self._problems, chunks))
        return xy

    def _inputs(
        self, xy: np.ndarray, e: np.ndarray, ff: np.ndarray, valid: np.ndarray
    ) -> np.ndarray:
        """u_0 of every robot: the QP's or, where it cannot be used, a fallback's (module
        docstring); the next solve of a robot whose QP was not used starts cold."""
        lay, horizon = self._layout, self.params.horizon
        ok = self._usable & np.isfinite(xy).all(axis=1)
        self._warm, self._failed = ok, ~ok
        self._warm_xy = xy  # read only where warm
        xs = xy[:, : lay.n_x]
        if ok.all():
            self._plans = xs[:, lay.n_e :].reshape(len(e), horizon, 2).copy()
            self._plan_age.fill(0)
            self._source.fill(FALLBACK_NONE)
            return self._plans[:, 0]
        self._plans[ok] = xs[ok, lay.n_e :].reshape(-1, horizon, 2)
        self._plan_age[ok] = 0
        failed = valid & ~ok
        self._plan_age[failed] += 1
        plan = failed & (self._plan_age < horizon)
        pid = failed & ~plan
        self._source.fill(FALLBACK_HOLD)  # the pose was not finite: hold
        self._source[ok], self._source[plan], self._source[pid] = (
            FALLBACK_NONE, FALLBACK_PLAN, FALLBACK_PID
        )  # fmt: skip
        u = ff - self._last_cmd
        u[ok] = self._plans[ok, 0]
        u[plan] = self._plans[plan, self._plan_age[plan]]
        kx, ky, kth = self._fallback.scheduled(ff[0], ff[1])
        u[pid, 0] = -(kx * e[pid, 0])
        u[pid, 1] = -(ky * e[pid, 1] + kth * e[pid, 2])
        return u

    def _rate_step(self, dt: float) -> np.ndarray:
        """(a_max Δt, α_max Δt), kept for the last Δt (read-only)."""
        if dt != self._step_dt:
            self._step_dt = dt
            self._step = np.array([self.params.accel_max, self.params.angular_accel_max]) * dt
        return self._step

    def _clip(self, cmd: np.ndarray, last: np.ndarray | None, dt: float) -> np.ndarray:
        """Project (V, Ω) onto the bounds and, given the last command, onto the rate limits.

        OSQP meets its constraints to within eps_abs only; this makes the limits exact.
        """
        lo, hi = self._bounds
        if last is not None:
            step = self._rate_step(dt)
            lo, hi = np.maximum(lo, last - step), np.minimum(hi, last + step)
        clipped: np.ndarray = np.minimum(np.maximum(cmd, lo), hi)  # np.clip, without its wrapper
        return clipped
