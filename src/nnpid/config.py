"""One typed, validated configuration: TOML in, defaults = the paper (§4).

Sections mirror the dataclasses they fill: [robot], [path], [timing], [reference], [pid_tv],
[kanayama], [nn_pid], [nn_pid_paper], [nn_pid_adaptive], [rpp], [mpc], [plant], [physics],
[train], and the section of any controller registered with its own parameters
(controllers/registry.py); top-level keys `seed`, `laps`, `budget` (robot-steps, budget.py) and
`model`.
An unknown key, a wrong type or an out-of-range value raises ValueError naming the file and the
field.
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import tomllib
import types
import typing
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Literal

import numpy as np

from nnpid.budget import BUDGET, over_budget
from nnpid.controllers.kanayama import KanayamaGains
from nnpid.controllers.mpc import MpcParams
from nnpid.controllers.nn_adaptive import NnAdaptiveConfig
from nnpid.controllers.nn_pid import NnPidConfig, online_variant, paper_variant
from nnpid.controllers.pid_tv import PidTvGains
from nnpid.controllers.pure_pursuit import NAV2_LEFT_OUT, RppParams
from nnpid.controllers.pure_pursuit import RENAMED as RPP_RENAMED
from nnpid.controllers.registry import REGISTRY, extra_sections
from nnpid.learning.settings import TrainSettings
from nnpid.plants.base import Plant
from nnpid.plants.disturbances import DISTURBANCES, make_plant
from nnpid.plants.mjcf import PhysicsParams
from nnpid.robot import Robot
from nnpid.trajectory.approximation import approximate
from nnpid.trajectory.nurbs import Nurbs, interpolate
from nnpid.trajectory.points import (
    PAPER_POINTS,
    Fit,
    Waypoints,
    check_points,
    drop_stops,
    is_recording,
    log,
)
from nnpid.trajectory.reference import Reference
from nnpid.trajectory.timing import TooLong, paper_timing, profile_timing, recorded_timing

TAUGHT = ("nn_pid", "nn_pid_paper", "nn_pid_adaptive")  # the networks taught by [pid_tv]
OVERSHOOT = 1.5  # a chord-length curve longer than this x its way-points' polygon gets a note


@dataclass(frozen=True)
class PathConfig:
    """points: way-points [[x, y], ...] in metres (default: Table 2); a closed list (first =
    last) gives a C²-closed curve. parametrization: "chord" (A9.1 default) or "centripetal".
    fit: "interpolate" (A9.1 through every point), "approximate" (a recording, within
    `tolerance` metres RMS, trajectory/approximation.py) or "auto" (approximate above
    RECORDING_POINTS points). times: one per point, seconds, strictly increasing: a timed
    path (trajectory/timing.py, recorded_timing; [timing] law, v_max and a_max are then not
    used), whose repeated points are stops."""

    points: tuple[tuple[float, float], ...] | None = None
    degree: int = 3
    parametrization: Literal["chord", "centripetal"] = "chord"
    fit: Fit = "auto"
    tolerance: float = 0.01
    times: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        if self.times is not None:
            if self.points is None or len(self.times) != len(self.points):
                count = "no points" if self.points is None else f"{len(self.points)} points"
                raise ValueError(f"path.times: {len(self.times)} times for {count}")
            times = np.array(self.times, dtype=float)
            if not np.all(np.isfinite(times)) or np.any(np.diff(times) <= 0):
                raise ValueError("path.times must be finite and strictly increasing")
        if self.degree < 1:
            raise ValueError(f"path.degree must be >= 1, got {self.degree}")
        if self.fit not in ("auto", "interpolate", "approximate"):
            raise ValueError(f"path.fit must be auto, interpolate or approximate, got {self.fit!r}")
        if not (math.isfinite(self.tolerance) and self.tolerance > 0):
            raise ValueError(f"path.tolerance must be a positive number, got {self.tolerance!r}")
        if self.parametrization not in ("chord", "centripetal"):
            raise ValueError(
                f"path.parametrization must be chord or centripetal, got {self.parametrization!r}"
            )


@dataclass(frozen=True)
class TimingConfig:
    """law: "paper" (eq. 13, uniform parameter steps) or "profile" (arc-length velocity profile
    with a_max, omega_max and the robot's wheel-speed limit). dt: control period Δt in s."""

    law: Literal["paper", "profile"] = "paper"
    dt: float = 0.1
    v_max: float = 0.3
    a_max: float = 0.5
    omega_max: float | None = None

    def __post_init__(self) -> None:
        if self.law not in ("paper", "profile"):
            raise ValueError(f"timing.law must be paper or profile, got {self.law!r}")
        for name in ("dt", "v_max", "a_max"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f"timing.{name} must be a positive number, got {value!r}")
        if self.omega_max is not None and not (
            math.isfinite(self.omega_max) and self.omega_max > 0
        ):
            raise ValueError(f"timing.omega_max must be positive, got {self.omega_max!r}")


@dataclass(frozen=True)
class ReferenceConfig:
    """feedforward: "consistent" (V_d, Ω_d that the exact step of eq. 2 turns into the next
    desired sample, docs/reference.md) or "paper" (eq. 13's chord speed and Ω_d = V_d κ of
    eqs. 14-15, as the paper writes them)."""

    feedforward: Literal["consistent", "paper"] = "consistent"

    def __post_init__(self) -> None:
        if self.feedforward not in ("consistent", "paper"):
            raise ValueError(
                f"reference.feedforward must be consistent or paper, got {self.feedforward!r}"
            )


@dataclass(frozen=True)
class PlantConfig:
    """kind: "kinematic" (the ideal model of eq. 2, optionally disturbed) or "mujoco" (the
    physics engine, docs/mujoco.md). scenario: a disturbance of the kinematic plant
    (plants/disturbances.py, e.g. "combined") or a physics scenario of MuJoCo ("nominal",
    "payload", "low_friction", "force_limit"). odometry: MuJoCo only, the controller gets the
    pose integrated from the wheel encoders instead of the simulated body's."""

    kind: Literal["kinematic", "mujoco"] = "kinematic"
    scenario: str = "nominal"
    odometry: bool = False

    @property
    def label(self) -> str:
        """e.g. "kinematic/combined" or "mujoco/low_friction (odometry)"."""
        return f"{self.kind}/{self.scenario}" + (" (odometry)" if self.odometry else "")

    def __post_init__(self) -> None:
        if self.kind not in ("kinematic", "mujoco"):
            raise ValueError(f"plant.kind must be kinematic or mujoco, got {self.kind!r}")
        if self.odometry and self.kind != "mujoco":
            raise ValueError("plant.odometry needs plant.kind = 'mujoco'")


@dataclass(frozen=True)
class Config:
    seed: int = 0
    laps: int = 2
    cost_threshold: float = 1e-6
    budget: float = BUDGET  # robot-steps a command may simulate (budget.py)
    robot: Robot = field(default_factory=Robot)
    path: PathConfig = field(default_factory=PathConfig)
    timing: TimingConfig = field(default_factory=TimingConfig)
    reference_config: ReferenceConfig = field(default_factory=ReferenceConfig)  # [reference]
    pid_tv: PidTvGains = field(default_factory=PidTvGains)
    kanayama: KanayamaGains = field(default_factory=KanayamaGains)
    nn_pid: NnPidConfig = field(default_factory=online_variant)
    nn_pid_paper: NnPidConfig = field(default_factory=paper_variant)
    nn_pid_adaptive: NnAdaptiveConfig = field(default_factory=NnAdaptiveConfig)
    rpp: RppParams = field(default_factory=RppParams)
    mpc: MpcParams = field(default_factory=MpcParams)
    plant: PlantConfig = field(default_factory=PlantConfig)
    physics: PhysicsParams = field(default_factory=PhysicsParams)
    train: TrainSettings = field(default_factory=TrainSettings)
    model: str | None = None  # model.json of `nnpid train`, for nn_pid_frozen (--model)
    # the sections of registered controllers that have no attribute here (see `section`)
    sections: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.seed < 0:
            raise ValueError(f"seed must be >= 0 (a numpy generator's seed), got {self.seed}")
        if self.laps < 2:
            raise ValueError(
                f"laps must be >= 2 (a training lap and a measured lap), got {self.laps}"
            )
        if not (math.isfinite(self.budget) and self.budget > 0):
            raise ValueError(f"budget must be a positive number of robot-steps, got {self.budget}")
        if not self.cost_threshold > 0:
            raise ValueError(f"cost_threshold must be positive, got {self.cost_threshold}")
        # Every network's teacher is the PID-TV of [pid_tv]: one sample controller, not two. A
        # network config keeps its default teacher, which is set to pid_tv here; one that names
        # another teacher is refused, not silently replaced.
        for key in TAUGHT:
            taught = getattr(self, key)
            if taught.teacher not in (self.pid_tv, PidTvGains()):
                raise ValueError(
                    f"{key}.teacher: a network's teacher is pid_tv ([pid_tv]); set pid_tv "
                    f"instead (to change pid_tv of a Config, build a new one)"
                )
            object.__setattr__(self, key, replace(taught, teacher=self.pid_tv))

    def section(self, name: str) -> Any:
        """The parameters in TOML section `name`: this Config's attribute ([pid_tv], [rpp], …)
        or a registered controller's own section (its dataclass's defaults if not given)."""
        if name in self.sections:
            return self.sections[name]
        params = extra_sections().get(name)
        if params is not None:
            return params()
        if name not in {spec.section for spec in REGISTRY.values()}:
            raise ValueError(f"no controller section [{name}]")
        return getattr(self, name)

    def points(self) -> np.ndarray:
        pts = PAPER_POINTS if self.path.points is None else np.array(self.path.points, dtype=float)
        if self.path.times is not None:  # a timed path's repeated points are stops
            pts = drop_stops(pts)
        return check_points(pts, self.path.degree, "path.points", self.path.fit)

    def with_waypoints(self, waypoints: Waypoints, source: str) -> tuple[Config, np.ndarray]:
        """This config with the way-points of a file (`--points`, errors naming `source`) and
        the checked points of its curve. A timed file's points and times become [path] points
        and times (its repeated points are stops); an untimed file leaves the config as it is."""
        degree, fit = self.path.degree, self.path.fit
        if waypoints.times is None:
            return self, check_points(waypoints.points, degree, source, fit, waypoints.lines)
        try:
            path = replace(self.path, points=tuple(map(tuple, waypoints.points.tolist())),
                           times=tuple(waypoints.times.tolist()))  # fmt: skip
        except ValueError as exc:
            raise ValueError(f"{source}: {exc}") from None
        return replace(self, path=path), check_points(
            drop_stops(waypoints.points), degree, source, fit
        )

    def curve(self, points: np.ndarray | None = None, warn: bool = False) -> Nurbs:
        """The path through (or, for a recording, near) the way-points. `warn`: log a note
        when a chord-length curve overshoots (is OVERSHOOT x longer than its polygon)."""
        pts = self.points() if points is None else points
        if is_recording(len(pts), self.path.fit):
            log.info("fitting %d recorded points to %g m", len(pts), self.path.tolerance)
            try:
                return approximate(pts, self.path.tolerance, self.path.degree)
            except ValueError as exc:
                raise ValueError(f"path.tolerance: {exc}") from None
        curve = interpolate(pts, self.path.degree, self.path.parametrization)
        if not warn or self.path.parametrization != "chord":
            return curve
        length, polygon = curve.arc_length(), np.sum(np.linalg.norm(np.diff(pts, axis=0), axis=1))
        if length > OVERSHOOT * polygon:
            other = interpolate(pts, self.path.degree, "centripetal").arc_length()
            log.warning(
                "note: path.parametrization = 'chord': the curve is %.3g m long, %.3gx its "
                "way-points' polygon (%.3g m): it overshoots between unevenly spaced points; "
                "'centripetal' gives %.3g m", length, length / polygon, polygon, other,
            )  # fmt: skip
        return curve

    def scenarios(self) -> tuple[str, ...]:
        """The scenario names the configured plant kind accepts."""
        if self.plant.kind == "kinematic":
            return DISTURBANCES
        return tuple(_mujoco().PHYSICS_SCENARIOS)

    def make_plant(self, scenario: str | None = None) -> Plant:
        """A fresh plant of the configured kind in `scenario` (default: plant.scenario)."""
        name = self.plant.scenario if scenario is None else scenario
        if name not in self.scenarios():
            raise ValueError(
                f"plant.scenario: unknown {name!r} for the {self.plant.kind} plant "
                f"(one of {', '.join(self.scenarios())})"
            )
        if self.plant.kind == "kinematic":
            return make_plant(name, self.robot)
        plant = _mujoco().make_mujoco_plant(name, self.robot, self.physics, self.plant.odometry)
        try:
            plant.substeps(self.timing.dt)
        except ValueError as exc:
            raise ValueError(f"physics.timestep: {exc}") from None
        return plant

    def reference(self, curve: Nurbs, robot_laps: int | None = None, what: str = "") -> Reference:
        """One lap (or the whole open path) of the configured time parametrisation and
        feedforward ([reference]). `robot_laps`: how many robot-laps the caller simulates on it
        (`what` says why); a lap whose samples times that exceed `budget` robot-steps is
        refused before it is sampled (ValueError naming the fields)."""
        t = self.timing
        limit = None if robot_laps is None else max(2, int(self.budget // robot_laps))
        try:
            if self.path.times is not None:
                ref = recorded_timing(curve, np.array(self.path.points, dtype=float),
                                      np.array(self.path.times), t.dt, limit)  # fmt: skip
                self._note_fast(ref)
            elif t.law == "paper":
                ref = paper_timing(curve, t.dt, t.v_max, max_samples=limit)
            else:
                ref = profile_timing(curve, t.dt, t.v_max, t.a_max, t.omega_max, self.robot,
                                     max_samples=limit)  # fmt: skip
        except TooLong as exc:
            limits = "v_max" if t.law == "paper" else "v_max, a_max, omega_max, robot"
            law = "path.times" if self.path.times else f"timing.law = {t.law!r}, {limits}"
            lap = (
                f"a {exc.duration:.4g} s lap of the {curve.arc_length():.4g} m path ({law}) "
                f"sampled every timing.dt = {t.dt:g} s"
            )
            raise over_budget(exc.samples * (robot_laps or 1), self.budget,
                              f"{lap} × {robot_laps} robot-laps ({what})") from None  # fmt: skip
        if self.reference_config.feedforward == "paper":
            return ref.with_paper_feedforward()
        return ref

    def _note_fast(self, ref: Reference) -> None:
        """A note when a timed path's feedforward asks more of the wheels than they can do."""
        limit = self.robot.max_wheel_speed
        if limit is None:
            return
        worst = float(np.max(np.abs(self.robot.wheel_speeds(ref.v, ref.omega))))
        if worst > limit:
            log.warning(
                "note: path.times: the recorded timing needs wheel speeds up to %.3g rad/s, "
                "above the robot's %.3g rad/s (robot.max_wheel_speed): the commands are clipped",
                worst, limit,
            )  # fmt: skip


def _mujoco() -> types.ModuleType:
    """nnpid.plants.mujoco, which needs the optional [physics] extra (the mujoco package)."""
    try:
        import nnpid.plants.mujoco as module
    except ImportError as exc:
        raise ValueError(
            f"plant.kind = 'mujoco' needs the physics extra: pip install 'nnpid[physics]' ({exc})"
        ) from None
    return module


def _convert(value: Any, hint: Any, where: str) -> Any:
    """Check/convert a TOML value against a type hint (dataclass, tuple, Literal, scalars)."""
    origin = typing.get_origin(hint)
    if dataclasses.is_dataclass(hint):
        if not isinstance(value, dict):
            raise ValueError(f"{where} must be a table")
        return _build(hint, value, where)  # type: ignore[arg-type]
    if origin in (typing.Union, types.UnionType):
        options = [a for a in typing.get_args(hint) if a is not type(None)]
        if value is False and len(options) == 1:
            return None  # `key = false` switches an optional feature off
        return _convert(value, options[0], where)
    if origin is Literal:
        if value not in typing.get_args(hint):
            raise ValueError(f"{where} must be one of {list(typing.get_args(hint))}, got {value!r}")
        return value
    if origin is tuple:
        if not isinstance(value, list):
            raise ValueError(f"{where} must be a list")
        args = typing.get_args(hint)
        if len(args) == 2 and args[1] is Ellipsis:
            return tuple(_convert(v, args[0], f"{where}[{i}]") for i, v in enumerate(value))
        if len(value) != len(args):
            raise ValueError(f"{where} must have {len(args)} entries, got {len(value)}")
        pairs = enumerate(zip(value, args, strict=True))
        return tuple(_convert(v, a, f"{where}[{i}]") for i, (v, a) in pairs)
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise ValueError(f"{where} must be a number, got {value!r}")
        return float(value)
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ValueError(f"{where} must be an integer, got {value!r}")
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise ValueError(f"{where} must be true or false, got {value!r}")
        return value
    if hint is str:
        if not isinstance(value, str):
            raise ValueError(f"{where} must be a string, got {value!r}")
        return value
    raise ValueError(f"{where}: unsupported setting")


def _unknown(cls: type, key: str, path: str, valid: list[str]) -> ValueError:
    """The error of an unknown key: renamed (RPP's old names), a Nav2 parameter left out, or
    the nearest valid key (difflib), if any is near."""
    if cls is RppParams and key in RPP_RENAMED:
        new = RPP_RENAMED[key]
        return ValueError(f"unknown key {path!r}: renamed {new!r} (Nav2's name, docs/baselines.md)")
    if cls is RppParams and key in NAV2_LEFT_OUT:
        return ValueError(f"unknown key {path!r}: a Nav2 parameter this RPP does not have "
                          "(docs/baselines.md)")  # fmt: skip
    near = difflib.get_close_matches(key, valid, n=1, cutoff=0.6)
    hint = f" (did you mean {near[0]!r}?)" if near else f" (valid: {', '.join(sorted(valid))})"
    return ValueError(f"unknown key {path!r}{hint}")


def _build(cls: type, table: dict[str, Any], where: str, base: Any = None) -> Any:
    hints = typing.get_type_hints(cls)
    names = {f.name for f in dataclasses.fields(cls) if f.init} - {
        "teacher",
        "reference_config",
        "sections",
    }
    valid = sorted(names | ({"reference", "nn_pid", "nn_pid_paper"} if cls is Config else set()))
    values = {}
    for key, value in table.items():
        path = f"{where}.{key}" if where else key
        if key not in names:
            raise _unknown(cls, key, path, valid)
        values[key] = _convert(value, hints[key], path)
    if base is not None:
        return replace(base, **values)
    return cls(**values)


def load_config(path: Path | None = None) -> Config:
    """Read a TOML file into a validated :class:`Config` (None: the paper's defaults)."""
    if path is None:
        return Config()
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    try:
        online = table.pop("nn_pid", {})
        paper = table.pop("nn_pid_paper", {})
        reference = table.pop("reference", {})
        sections = {}
        for key, params in extra_sections().items():
            if key in table:
                value = table.pop(key)
                if not isinstance(value, dict):
                    raise ValueError(f"{key} must be a table")
                sections[key] = _build(params, value, key)
        config = _build(Config, table, "")
        config = replace(config, sections=sections)
        if not isinstance(reference, dict):
            raise ValueError("reference must be a table")
        config = replace(config, reference_config=_build(ReferenceConfig, reference, "reference"))
        for key, value, base in (("nn_pid", online, online_variant()),
                                 ("nn_pid_paper", paper, paper_variant())):  # fmt: skip
            if not isinstance(value, dict):
                raise ValueError(f"{key} must be a table")
            if value:
                config = replace(config, **{key: _build(NnPidConfig, value, key, base)})
        # [path] points are checked here, so that their errors name the file (a recording's
        # duplicates are dropped once, with their notice)
        if config.path.points is not None and config.path.times is None:
            points = tuple(map(tuple, config.points().tolist()))
            config = replace(config, path=replace(config.path, points=points))
        elif config.path.points is not None:  # a timed path keeps its stops for the timing
            config.points()
    except (ValueError, TypeError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    return config
