"""The sampled reference a controller tracks: desired poses and a consistent feedforward.

A :class:`Reference` holds, at the control instants t_k = k Δt, the desired pose
q_d = (x_d, y_d, θ_d) (θ_d unwrapped, i.e. continuous), the feedforward (V_d, Ω_d) held over
[t_k, t_k+1), the signed curvature κ (inverse of eq. 15) and the arc length s.

The feedforward is *consistent with the exact zero-order-hold step* of eq. (2): over one step the
robot moves on a circular arc, so Ω_d,k = (θ_d,k+1 - θ_d,k)/Δt and V_d,k is the length of the
arc with that heading change whose chord joins the two desired positions, divided by Δt — eq.
(13) with ΔS the arc instead of the chord. A robot that starts on the path with zero error is
then carried from sample to sample by the feedforward alone; what remains is the tiny mismatch
between the chord direction and the mean of the two tangent headings (third order in Δt).
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np


@dataclass(frozen=True)
class Reference:
    """Desired motion sampled at the control period (all arrays have length N)."""

    dt: float
    t: np.ndarray
    pose: np.ndarray  # (N, 3): x_d, y_d, θ_d (unwrapped)
    v: np.ndarray  # V_d, held over [t_k, t_k+1)
    omega: np.ndarray  # Ω_d, held over [t_k, t_k+1)
    kappa: np.ndarray  # signed curvature, 1/ρ of eq. (15)
    s: np.ndarray  # arc length from the start of the first lap
    lap: np.ndarray  # lap index of each sample
    closed: bool

    def __post_init__(self) -> None:
        n = len(self.t)
        if n < 2:
            raise ValueError("reference needs at least two samples")
        for name in ("v", "omega", "kappa", "s", "lap"):
            if len(getattr(self, name)) != n:
                raise ValueError(
                    f"reference.{name} has {len(getattr(self, name))} samples, not {n}"
                )
        if self.pose.shape != (n, 3):
            raise ValueError(f"reference.pose must have shape ({n}, 3), got {self.pose.shape}")

    @property
    def n_samples(self) -> int:
        return len(self.t)

    @property
    def duration(self) -> float:
        return float(self.t[-1] - self.t[0])

    @property
    def length(self) -> float:
        return float(self.s[-1] - self.s[0])

    def direction_changes(self) -> np.ndarray:
        """Indices where the path changes turning direction (sign change of κ, Table 3)."""
        sign = np.sign(self.kappa)
        nz = np.flatnonzero(sign != 0)
        flips: np.ndarray = nz[1:][sign[nz[1:]] != sign[nz[:-1]]]
        return flips

    def with_paper_feedforward(self) -> Reference:
        """The same desired poses with the paper's literal feedforward (eqs. 13-15).

        V_d,k = |p_k+1 - p_k| / Δt (eq. 13: the chord), Ω_d,k = V_d,k κ_k (eqs. 14-15: V_d/ρ with
        the sign of the turn). It is not what the exact step of eq. (2) needs, so a robot driven
        by it alone drifts off the path; the last sample holds the previous values.
        """
        chord = np.linalg.norm(np.diff(self.pose[:, :2], axis=0), axis=1) / self.dt
        v = np.append(chord, chord[-1])
        return replace(self, v=v, omega=v * self.kappa)

    def laps(self, n: int) -> Reference:
        """The same closed path driven `n` times in a row (one lap is this reference)."""
        if not self.closed:
            raise ValueError("only a closed path can be driven for several laps")
        if n < 1:
            raise ValueError(f"laps must be >= 1, got {n}")
        per = self.n_samples - 1  # the last sample of a lap is the first of the next
        turn = self.pose[-1, 2] - self.pose[0, 2]
        idx = np.append(np.tile(np.arange(per), n), per)
        lap = np.append(np.repeat(np.arange(n), per), n - 1)
        offset = lap.astype(float)
        pose = self.pose[idx].copy()
        pose[:, 2] += offset * turn
        return replace(
            self,
            t=self.t[idx] + offset * self.duration,
            pose=pose,
            v=self.v[idx],
            omega=self.omega[idx],
            kappa=self.kappa[idx],
            s=self.s[idx] + offset * self.length,
            lap=lap,
        )


def consistent_feedforward(
    xy: np.ndarray, theta: np.ndarray, dt: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(V_d, Ω_d) per step that the exact step of eq. (2) turns into the next desired sample.

    Ω_d,k = Δθ_k / Δt (eq. 14 with ρ the radius of the step's arc) and V_d,k = |chord_k| /
    (Δt sinc(Δθ_k / 2)) (eq. 13 with the arc length). The last sample holds the previous values.
    dt: the period, or one per step (N - 1 of them) for samples not evenly spaced.
    """
    dtheta = np.diff(theta)
    chord = np.linalg.norm(np.diff(xy, axis=0), axis=1)
    v = chord / (dt * np.sinc(dtheta / (2 * np.pi)))
    omega = dtheta / dt
    return np.append(v, v[-1]), np.append(omega, omega[-1])


def from_samples(
    xy: np.ndarray, theta: np.ndarray, kappa: np.ndarray, s: np.ndarray, dt: float, closed: bool
) -> Reference:
    """Build a one-lap :class:`Reference` from path samples taken every Δt seconds."""
    if len(xy) < 2 or len(theta) != len(xy):
        raise ValueError(f"reference needs at least two samples, one heading each; got {len(xy)}")
    v, omega = consistent_feedforward(xy, theta, dt)
    n = len(xy)
    return Reference(
        dt=dt,
        t=np.arange(n) * dt,
        pose=np.column_stack([xy, theta]),
        v=v,
        omega=omega,
        kappa=np.asarray(kappa, dtype=float),
        s=np.asarray(s, dtype=float),
        lap=np.zeros(n, dtype=int),
        closed=closed,
    )
