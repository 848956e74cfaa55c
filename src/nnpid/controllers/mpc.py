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

with Δu_0 = u_0 - u applied at k - 1. The sparsity never changes: after the set-up on the first
command only q, l, u and the values of A are updated, and OSQP warm-starts from its last solution.
docs/baselines.md gives the defaults and measurements.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from nnpid.controllers.pid_tv import PidTvGains
from nnpid.errors import global_error, robot_frame_error, to_robot_frame
from nnpid.robot import unicycle_step
from nnpid.trajectory.reference import Reference

# Structural non-zeros of A_j and B_j: (row, column) pairs, fixed whatever (V_d, Ω_d).
A_PATTERN = ((0, 0), (0, 1), (0, 2), (1, 0), (1, 1), (1, 2), (2, 2))
B_PATTERN = ((0, 0), (0, 1), (1, 0), (1, 1), (2, 1))


@dataclass(frozen=True)
class MpcParams:
    """Parameters of :class:`LtvMpc` (defaults and reasons: docs/baselines.md).

    horizon: N, the number of predicted steps.  q: diagonal of Q on (e_x, e_y, e_θ) in 1/m², 1/m²,
    1/rad².  r: diagonal of R on (u_1, u_2).  r_delta: diagonal of R_Δ on the input steps.
    terminal_weight: w, the terminal cost is w Q.  v_min, v_max: bounds on V in m/s.
    omega_max: bound on |Ω| in rad/s.  accel_max: a_max in m/s².  angular_accel_max: α_max in
    rad/s².  eps_abs, eps_rel, max_iter: OSQP's tolerances and iteration limit.
    """

    horizon: int = 15
    q: tuple[float, float, float] = (100.0, 100.0, 1.0)
    r: tuple[float, float] = (1.0, 0.1)
    r_delta: tuple[float, float] = (1.0, 0.1)
    terminal_weight: float = 10.0
    v_min: float = 0.0
    v_max: float = 0.5
    omega_max: float = 2.0
    accel_max: float = 1.0
    angular_accel_max: float = 3.2
    eps_abs: float = 1e-7
    eps_rel: float = 1e-7
    max_iter: int = 4000

    def __post_init__(self) -> None:
        if not 1 <= self.horizon <= 100:
            raise ValueError(f"mpc.horizon must be between 1 and 100, got {self.horizon!r}")
        for name, size in (("q", 3), ("r", 2), ("r_delta", 2)):
            value = getattr(self, name)
            if len(value) != size or not all(math.isfinite(w) and w >= 0 for w in value):
                raise ValueError(f"mpc.{name} must be {size} non-negative numbers, got {value!r}")
        if not all(w > 0 for w in self.r):
            raise ValueError(f"mpc.r must be positive (a strictly convex QP), got {self.r!r}")
        for name in ("terminal_weight", "v_max", "omega_max", "accel_max", "angular_accel_max",
                     "eps_abs", "eps_rel"):  # fmt: skip
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"mpc.{name} must be positive, got {value!r}")
        if not (math.isfinite(self.v_min) and self.v_min < self.v_max):
            raise ValueError(f"mpc.v_min must be below v_max, got {self.v_min!r}")
        if self.max_iter < 1:
            raise ValueError(f"mpc.max_iter must be >= 1, got {self.max_iter!r}")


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

    def matrix_values(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Values of the constraint matrix in CSC order for the models (A_j, B_j)."""
        a_vals = -a[:, [r for r, _ in A_PATTERN], [c for _, c in A_PATTERN]]
        b_vals = -b[:, [r for r, _ in B_PATTERN], [c for _, c in B_PATTERN]]
        return np.concatenate([self.fixed, a_vals.ravel(), b_vals.ravel()])[self.order]

    def matrix(self, values: np.ndarray) -> sp.csc_matrix:
        return sp.csc_matrix((values, self.indices, self.indptr), shape=(self.n_rows, self.n_x))


class LtvMpc:
    """LTV-MPC trajectory tracker, one warm-started OSQP problem per robot."""

    name = "mpc"

    def __init__(self, params: MpcParams | None = None) -> None:
        self.params = params or MpcParams()
        self._layout = _Layout(self.params)
        self._fallback = PidTvGains()
        self.reset()

    def reset(self, n_robots: int = 1, *, seed: int | None = None) -> None:
        """Forget the solvers (set up again on the next command), plans and last commands."""
        horizon = self.params.horizon
        self._solvers: list[osqp.OSQP] = []
        self._last_cmd = np.zeros((n_robots, 2))  # applied (V, Ω) at k - 1
        self._last_u = np.zeros((n_robots, 2))  # applied (u_1, u_2) at k - 1
        self._started = False
        self._plans = np.zeros((n_robots, horizon, 2))
        self._plan_age = np.full(n_robots, horizon)  # age >= horizon: no plan left to shift
        self._failed = np.zeros(n_robots, dtype=bool)
        self._solve_us = np.zeros(n_robots)

    def command(self, k: int, pose: np.ndarray, ref: Reference) -> tuple[np.ndarray, np.ndarray]:
        ff = np.array([ref.v[k], ref.omega[k]])
        e = robot_frame_error(ref.pose[k], pose)
        if not self._started:  # before its first command the robot drives the feedforward
            self._last_cmd = self._clip(np.tile(ff, (len(e), 1)), None, ref.dt)
            self._last_u = ff - self._last_cmd
        ax, lower, upper = self._shared_problem(k, ref)
        if not self._started:
            self._solvers = [self._setup(ax, lower, upper) for _ in range(len(e))]
            self._started = True
        u = np.empty((len(e), 2))
        for i, solver in enumerate(self._solvers):
            grad, lo, hi = self._robot_vectors(lower, upper, e[i], ff, i, ref.dt)
            u[i] = self._solve(i, solver, ax, grad, lo, hi, e[i], ff)
        cmd = self._clip(ff - u, self._last_cmd, ref.dt)
        self._last_cmd, self._last_u = cmd, ff - cmd
        return cmd[:, 0].copy(), cmd[:, 1].copy()

    def telemetry(self) -> dict[str, np.ndarray]:
        return {"solver_failed": self._failed.copy(), "solve_time_us": self._solve_us.copy()}

    def _shared_problem(self, k: int, ref: Reference) -> tuple[np.ndarray, ...]:
        """A's values and the l, u of every row but e_0 and the first rate row, over the horizon.

        Past the end of the reference its last feedforward is held (and the path extended by it).
        """
        p, lay = self.params, self._layout
        idx = np.minimum(np.arange(k, k + p.horizon + 1), ref.n_samples - 1)
        v_d, omega_d = ref.v[idx[:-1]], ref.omega[idx[:-1]]
        residual = reference_residual(ref.pose[idx], v_d, omega_d, ref.dt)
        residual[idx[1:] == idx[:-1]] = 0.0
        lower, upper = np.zeros(lay.n_rows), np.zeros(lay.n_rows)
        lower[3 : lay.n_e] = upper[3 : lay.n_e] = residual.ravel()
        bounds = slice(lay.row_bounds, lay.row_rates)
        lower[bounds] = np.column_stack([v_d - p.v_max, omega_d - p.omega_max]).ravel()
        upper[bounds] = np.column_stack([v_d - p.v_min, omega_d + p.omega_max]).ravel()
        step = self._rate_step(ref.dt)
        change = np.diff(np.column_stack([v_d, omega_d]), axis=0)  # Δ of the feedforward
        lower[lay.row_rates + 2 :] = (change - step).ravel()
        upper[lay.row_rates + 2 :] = (change + step).ravel()
        return lay.matrix_values(*error_model(v_d, omega_d, ref.dt)), lower, upper

    def _robot_vectors(
        self, lower: np.ndarray, upper: np.ndarray, e: np.ndarray, ff: np.ndarray, i: int, dt: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """q, l, u of robot i: its error e_0, its first rate row and its Δu_0 penalty."""
        lay = self._layout
        lower, upper = lower.copy(), upper.copy()
        lower[:3] = upper[:3] = e
        first = slice(lay.row_rates, lay.row_rates + 2)
        lower[first] = ff - self._last_cmd[i] - self._rate_step(dt)
        upper[first] = ff - self._last_cmd[i] + self._rate_step(dt)
        grad = np.zeros(lay.n_x)
        grad[lay.n_e : lay.n_e + 2] = -2 * np.asarray(self.params.r_delta) * self._last_u[i]
        return grad, lower, upper

    def _setup(self, ax: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> osqp.OSQP:
        p, lay = self.params, self._layout
        solver = osqp.OSQP()
        solver.setup(lay.hessian, np.zeros(lay.n_x), lay.matrix(ax), lower, upper, verbose=False,
                     eps_abs=p.eps_abs, eps_rel=p.eps_rel, max_iter=p.max_iter,
                     warm_starting=True, polishing=False)  # fmt: skip
        return solver

    def _solve(
        self,
        i: int,
        solver: osqp.OSQP,
        ax: np.ndarray,
        grad: np.ndarray,
        lower: np.ndarray,
        upper: np.ndarray,
        e: np.ndarray,
        ff: np.ndarray,
    ) -> np.ndarray:
        """u_0 of robot i: the QP's, or on failure the fallback; records the time and status."""
        n_e, horizon = self._layout.n_e, self.params.horizon
        start = time.perf_counter()
        solver.update(q=grad, l=lower, u=upper, Ax=ax)
        result = solver.solve(raise_error=False)
        self._solve_us[i] = 1e6 * (time.perf_counter() - start)
        self._failed[i] = result.info.status_val != osqp.SolverStatus.OSQP_SOLVED
        if not self._failed[i]:
            self._plans[i] = result.x[n_e:].reshape(horizon, 2)
            self._plan_age[i] = 0
            return self._plans[i, 0]
        self._plan_age[i] += 1
        if self._plan_age[i] < horizon:  # the last good plan, shifted
            return self._plans[i, self._plan_age[i]]
        kx, ky, kth = self._fallback.scheduled(ff[0], ff[1])  # PID-TV's proportional law
        return -np.array([kx * e[0], ky * e[1] + kth * e[2]])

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
        return np.clip(cmd, lo, hi)
