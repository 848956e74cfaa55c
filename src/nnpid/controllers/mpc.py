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
reference (:class:`_ReferenceModel`). All robots of a batch share one OSQP problem: per step its
constraint matrix is updated (one KKT factorisation for the whole batch), and per robot only q, l,
u are updated and the solver is warm-started from that robot's own last solution, shifted by one
step. Two details keep a robot's solve independent of the other robots', so that a robot of a
batch and the same robot alone get bit-identical commands: q is zero while OSQP re-scales the
data after the matrix update (its cost scaling depends on q), and OSQP's adaptive ρ is restored
to its initial value after a solve that changed it. docs/baselines.md gives the defaults,
measurements and timings.
"""

from __future__ import annotations

import time
from typing import Annotated

import numpy as np
import osqp
import scipy.sparse as sp
from pydantic import Field
from pydantic.dataclasses import dataclass

from nnpid.controllers.pid_tv import PidTvGains
from nnpid.errors import global_error, robot_frame_error, to_robot_frame
from nnpid.robot import unicycle_step
from nnpid.trajectory.reference import Reference
from nnpid.validation import STRICT, Count, NonNegative2, NonNegative3, Positive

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

# OSQP statuses whose solution is used. SOLVED_INACCURATE: max_iter was reached with every
# residual within 10 eps; the solution is projected onto the limits like any other.
_USABLE = (osqp.SolverStatus.OSQP_SOLVED, osqp.SolverStatus.OSQP_SOLVED_INACCURATE)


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
        self.hessian = self._hessian(params)
        rows, cols, self.fixed = self._fixed_entries()
        j = np.arange(n)
        a_rows = [3 + 3 * j + r for r, _ in A_PATTERN]
        a_cols = [3 * j + c for _, c in A_PATTERN]
        b_rows = [3 + 3 * j + r for r, _ in B_PATTERN]
        b_cols = [self.n_e + 2 * j + c for _, c in B_PATTERN]
        rows = np.concatenate([rows, np.ravel(a_rows, order="F"), np.ravel(b_rows, order="F")])
        cols = np.concatenate([cols, np.ravel(a_cols, order="F"), np.ravel(b_cols, order="F")])
        marker = np.arange(1, len(rows) + 1, dtype=float)
        pattern = sp.csc_matrix((marker, (rows, cols)), shape=(self.n_rows, self.n_x))
        pattern.sort_indices()
        self.indices, self.indptr = pattern.indices.copy(), pattern.indptr.copy()
        self.order = pattern.data.astype(int) - 1  # CSC slot -> entry of our list
        # Warm start shifted by one step: stage j takes stage j + 1's values, the last is kept.
        stages = [(0, 3, n + 1), (self.n_e, 2, n)]  # (first index, width, stages) in x
        self.shift_x = self._shift(self.n_x, stages)
        rows_y = [(0, 3, n + 1), (self.row_bounds, 2, n), (self.row_rates, 2, n)]
        self.shift_y = self._shift(self.n_rows, rows_y)

    @staticmethod
    def _shift(size: int, blocks: list[tuple[int, int, int]]) -> np.ndarray:
        index = np.arange(size)
        for first, width, stages in blocks:
            source = np.minimum(np.arange(stages) + 1, stages - 1)
            index[first : first + width * stages] = (
                first + width * source[:, None] + np.arange(width)
            ).ravel()
        return index

    def _hessian(self, params: MpcParams) -> sp.csc_matrix:
        """Upper triangle of P in ½ xᵀ P x (constant: the weights never change)."""
        n, q, r, rd = self.n, np.asarray(params.q), np.asarray(params.r), np.asarray(params.r_delta)
        e_diag = np.concatenate([np.zeros(3), np.tile(q, n - 1), params.terminal_weight * q])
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
        values: np.ndarray = np.concatenate(
            [self.fixed, model[:, :7].ravel(), model[:, 7:].ravel()]
        )[self.order]
        return values

    def matrix_values(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Values of the constraint matrix in CSC order for the models (A_j, B_j)."""
        return self.values_from(model_values(a, b))

    def matrix(self, values: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((values, self.indices, self.indptr), shape=(self.n_rows, self.n_x))


class _ReferenceModel:
    """Everything of the QP that depends on the reference only, for each of its samples.

    values: (K, 12) of :func:`model_values`; residual: (K, 3) c_j, zero at the last sample
    (past the end the last feedforward is held and the path extended by it); ff: (K, 2) the
    feedforward; lower, upper: (K, 2) the bounds on u_j from those on (V, Ω).
    """

    def __init__(self, ref: Reference, params: MpcParams) -> None:
        self.ref = ref  # held, so that `is` identifies the reference this model was built for
        v_d, omega_d = ref.v, ref.omega
        self.values = model_values(*error_model(v_d, omega_d, ref.dt))
        self.residual = np.zeros((ref.n_samples, 3))
        self.residual[:-1] = reference_residual(ref.pose, v_d[:-1], omega_d[:-1], ref.dt)
        self.ff = np.column_stack([v_d, omega_d])
        self.lower = np.column_stack([v_d - params.v_max, omega_d - params.omega_max])
        self.upper = np.column_stack([v_d - params.v_min, omega_d + params.omega_max])


class LtvMpc:
    """LTV-MPC trajectory tracker: one OSQP problem shared by the batch, warm-started per robot.

    Telemetry, each of shape (M,): ``solver_failed`` (bool: the QP's solution was not used),
    ``fallback`` (int: FALLBACK_NONE, _PLAN, _PID or _HOLD), ``solver_status`` (OSQP's status_val;
    0 if OSQP was not called or raised), ``iterations`` (OSQP's), ``solve_time_us`` (wall time of
    the robot's update, warm start and solve).
    """

    name = "mpc"

    def __init__(self, params: MpcParams | None = None) -> None:
        self.params = params or MpcParams()
        self._layout = _Layout(self.params)
        self._fallback = PidTvGains()
        self._model: _ReferenceModel | None = None
        self.reset()

    def reset(
        self, n_robots: int = 1, *, seed: int | None = None, keep_learned: bool = False
    ) -> None:
        """Forget the solver (set up again on the next command), plans and last commands."""
        horizon, lay = self.params.horizon, self._layout
        self._solver: osqp.OSQP | None = None
        self._last_cmd = np.zeros((n_robots, 2))  # applied (V, Ω) at k - 1
        self._last_u = np.zeros((n_robots, 2))  # applied (u_1, u_2) at k - 1
        self._started = False
        self._plans = np.zeros((n_robots, horizon, 2))
        self._plan_age = np.full(n_robots, horizon)  # age >= horizon: no plan left to shift
        self._warm_x = np.zeros((n_robots, lay.n_x))  # each robot's last solution (unshifted)
        self._warm_y = np.zeros((n_robots, lay.n_rows))
        self._warm = np.zeros(n_robots, dtype=bool)
        self._failed = np.zeros(n_robots, dtype=bool)
        self._source = np.zeros(n_robots, dtype=np.int8)
        self._status = np.zeros(n_robots, dtype=np.int64)
        self._iterations = np.zeros(n_robots, dtype=np.int64)
        self._solve_us = np.zeros(n_robots)

    def command(self, k: int, pose: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        ff = np.array([ref.v[k], ref.omega[k]])
        pose = np.asarray(pose, dtype=float)
        valid = np.all(np.isfinite(pose), axis=1)
        e = robot_frame_error(ref.pose[k], np.where(valid[:, None], pose, ref.pose[k]))
        if not self._started:  # before its first command the robot drives the feedforward
            self._last_cmd = self._clip(np.tile(ff, (len(e), 1)), None, ref.dt)
            self._last_u = ff - self._last_cmd
        ax, lower, upper = self._shared_problem(k, ref)
        solver = self._shared_solver(ax, lower, upper)
        self._started = True
        u = np.empty((len(e), 2))
        for i in range(len(e)):
            if valid[i]:
                u[i] = self._robot_input(i, solver, lower, upper, e[i], ff, ref.dt)
            else:  # never handed to OSQP; the next solve of this robot starts cold
                self._status[i], self._iterations[i], self._solve_us[i] = 0, 0, 0.0
                self._failed[i], self._source[i], self._warm[i] = True, FALLBACK_HOLD, False
                u[i] = ff - self._last_cmd[i]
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

    def _shared_problem(self, k: int, ref: Reference) -> tuple[np.ndarray, ...]:
        """A's values and the l, u of every row but e_0 and the first rate row, over the horizon.

        Past the end of the reference its last feedforward is held (and the path extended by it).
        """
        p, lay = self.params, self._layout
        if self._model is None or self._model.ref is not ref:
            self._model = _ReferenceModel(ref, p)
        model = self._model
        j = np.minimum(np.arange(k, k + p.horizon), ref.n_samples - 1)
        lower, upper = np.zeros(lay.n_rows), np.zeros(lay.n_rows)
        lower[3 : lay.n_e] = upper[3 : lay.n_e] = model.residual[j].ravel()
        lower[lay.row_bounds : lay.row_rates] = model.lower[j].ravel()
        upper[lay.row_bounds : lay.row_rates] = model.upper[j].ravel()
        step = self._rate_step(ref.dt)
        change = np.diff(model.ff[j], axis=0)  # Δ of the feedforward
        lower[lay.row_rates + 2 :] = (change - step).ravel()
        upper[lay.row_rates + 2 :] = (change + step).ravel()
        return lay.values_from(model.values[j]), lower, upper

    def _shared_solver(self, ax: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> osqp.OSQP:
        """The batch's OSQP problem with this step's constraint matrix (one factorisation)."""
        p, lay = self.params, self._layout
        if self._solver is None:
            self._solver = osqp.OSQP()
            self._solver.setup(lay.hessian, np.zeros(lay.n_x), lay.matrix(ax), lower, upper,
                               verbose=False, eps_abs=p.eps_abs, eps_rel=p.eps_rel,
                               max_iter=p.max_iter, check_termination=p.check_termination,
                               rho=p.rho, warm_starting=True, polishing=False)  # fmt: skip
            self._rho = float(self._solver.settings.rho)
        else:  # q = 0 while the data are re-scaled, so the scaling is the same for every robot
            self._solver.update(q=np.zeros(lay.n_x), Ax=ax)
        return self._solver

    def _robot_input(
        self,
        i: int,
        solver: osqp.OSQP,
        lower: np.ndarray,
        upper: np.ndarray,
        e: np.ndarray,
        ff: np.ndarray,
        dt: float,
    ) -> np.ndarray:
        """u_0 of robot i: the QP's or, if it cannot be used, a fallback's (module docstring)."""
        lay = self._layout
        lower, upper = lower.copy(), upper.copy()
        lower[:3] = upper[:3] = e
        first = slice(lay.row_rates, lay.row_rates + 2)
        lower[first] = ff - self._last_cmd[i] - self._rate_step(dt)
        upper[first] = ff - self._last_cmd[i] + self._rate_step(dt)
        grad = np.zeros(lay.n_x)
        grad[lay.n_e : lay.n_e + 2] = -2 * np.asarray(self.params.r_delta) * self._last_u[i]
        start = time.perf_counter()
        solution = self._solve(i, solver, grad, lower, upper)
        self._solve_us[i] = 1e6 * (time.perf_counter() - start)
        self._failed[i] = solution is None
        if solution is not None:
            self._plans[i] = solution[lay.n_e :].reshape(-1, 2)
            self._plan_age[i], self._source[i] = 0, FALLBACK_NONE
            command: np.ndarray = self._plans[i, 0]
            return command
        self._plan_age[i] += 1
        if self._plan_age[i] < self.params.horizon:
            self._source[i] = FALLBACK_PLAN
            command = self._plans[i, self._plan_age[i]]
            return command
        self._source[i] = FALLBACK_PID
        kx, ky, kth = self._fallback.scheduled(ff[0], ff[1])
        return -np.array([kx * e[0], ky * e[1] + kth * e[2]])

    def _solve(
        self, i: int, solver: osqp.OSQP, grad: np.ndarray, lower: np.ndarray, upper: np.ndarray
    ) -> np.ndarray | None:
        """Robot i's QP from its own shifted warm start; its solution x, or None if unusable.

        OSQP errors are caught (the controller never raises); the next solve then starts cold.
        """
        lay = self._layout
        try:
            solver.update(q=grad, l=lower, u=upper)
            if self._warm[i]:
                solver.warm_start(x=self._warm_x[i, lay.shift_x], y=self._warm_y[i, lay.shift_y])
            else:
                solver.warm_start(x=np.zeros(lay.n_x), y=np.zeros(lay.n_rows))
            result = solver.solve(raise_error=False)
            self._status[i], self._iterations[i] = result.info.status_val, result.info.iter
            if result.info.rho_updates:  # the next robot starts from the same ρ as this one
                solver.update_settings(rho=self._rho)
            x, y = np.array(result.x, dtype=float), np.array(result.y, dtype=float)
        except (osqp.OSQPException, ValueError, RuntimeError, TypeError):
            self._warm[i] = False
            return None
        usable = self._status[i] in _USABLE and np.all(np.isfinite(x)) and np.all(np.isfinite(y))
        self._warm[i] = bool(usable)
        if not usable:
            return None
        self._warm_x[i], self._warm_y[i] = x, y
        return x

    def _rate_step(self, dt: float) -> np.ndarray:
        return np.array([self.params.accel_max, self.params.angular_accel_max]) * dt

    def _clip(self, cmd: np.ndarray, last: np.ndarray | None, dt: float) -> np.ndarray:
        """Project (V, Ω) onto the bounds and, given the last command, onto the rate limits.

        OSQP meets its constraints to within eps_abs only; this makes the limits exact.
        """
        p = self.params
        lo, hi = np.array([p.v_min, -p.omega_max]), np.array([p.v_max, p.omega_max])
        if last is not None:
            lo, hi = (
                np.maximum(lo, last - self._rate_step(dt)),
                np.minimum(hi, last + self._rate_step(dt)),
            )
        clipped: np.ndarray = np.clip(cmd, lo, hi)
        return clipped
