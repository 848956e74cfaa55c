"""One typed, validated configuration: TOML in, defaults = the paper (§4).

Sections mirror the dataclasses they fill: [robot], [path], [timing], [reference], [pid_tv],
[kanayama], [nn_pid], [nn_pid_paper], [nn_pid_adaptive], [rpp], [mpc], [plant], [physics],
[train], and the section of any controller registered with its own parameters
(controllers/registry.py); top-level keys `seed`, `laps`, `cost_threshold`, `budget`
(robot-steps, budget.py) and `model`. Every class is a strict pydantic dataclass
(validation.py): a bad value is refused at construction, from Python as from a file, and
:func:`load_config` reports it as ``FILE: [section] key: what is wrong; expected …``.
docs/configuration.md is written from these classes (:func:`nnpid.schema.markdown`).
"""

from __future__ import annotations

import json
import tomllib
import types
from dataclasses import field, fields, replace
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, Literal, TypeVar

import numpy as np
from pydantic import Field, TypeAdapter, ValidationError
from pydantic.dataclasses import dataclass

from nnpid.budget import BUDGET, over_budget
from nnpid.controllers.kanayama import KanayamaGains
from nnpid.controllers.mpc import MpcParams
from nnpid.controllers.nn_adaptive import NnAdaptiveConfig
from nnpid.controllers.nn_pid import NnPidConfig, online_variant, paper_variant
from nnpid.controllers.pid_tv import PidTvGains
from nnpid.controllers.pure_pursuit import RppParams
from nnpid.controllers.registry import REGISTRY, extra_sections
from nnpid.learning.settings import TrainSettings
from nnpid.names import DISTURBANCES
from nnpid.plants.base import Plant
from nnpid.plants.disturbances import make_plant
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
from nnpid.validation import OFF, STRICT, NonNegativeInt, Positive, describe

if TYPE_CHECKING:  # needs the physics extra at run time: imported by _mujoco()
    from nnpid.plants.mujoco import MujocoPlant

TAUGHT = ("nn_pid", "nn_pid_paper", "nn_pid_adaptive")  # the networks taught by [pid_tv]
OVERSHOOT = 1.5  # a chord-length curve longer than this x its way-points' polygon gets a note
# Config's fields under another name in a file, and those a file cannot set
TOML_NAMES = {"reference_config": "reference"}
NOT_KEYS = ("sections", "teacher")
VARIANTS = {"nn_pid": online_variant, "nn_pid_paper": paper_variant}  # a table's base
T = TypeVar("T")


@dataclass(frozen=True, config=STRICT)
class PathConfig:
    """points: way-points [[x, y], ...] in metres (default: Table 2); a closed list (first =
    last) gives a C²-closed curve. parametrization: "chord" (A9.1 default) or "centripetal".
    fit: "interpolate" (A9.1 through every point), "approximate" (a recording, within
    `tolerance` metres RMS, trajectory/approximation.py) or "auto" (approximate above
    RECORDING_POINTS points). times: one per point, seconds, strictly increasing: a timed
    path (trajectory/timing.py, recorded_timing; [timing] law, v_max and a_max are then not
    used), whose repeated points are stops."""

    points: Annotated[tuple[tuple[float, float], ...] | None, OFF] = None
    degree: Annotated[int, Field(ge=1)] = 3
    parametrization: Literal["chord", "centripetal"] = "chord"
    fit: Fit = "auto"
    tolerance: Positive = 0.01
    times: Annotated[tuple[float, ...] | None, OFF] = None

    def __post_init__(self) -> None:
        if self.times is None:
            return
        if self.points is None or len(self.times) != len(self.points):
            count = "no points" if self.points is None else f"{len(self.points)} points"
            raise ValueError(
                f"times: got {len(self.times)} times; expected one per point ({count})"
            )
        if np.any(np.diff(self.times) <= 0):
            raise ValueError("times: got times that do not increase; expected strictly increasing")


@dataclass(frozen=True, config=STRICT)
class TimingConfig:
    """law: "paper" (eq. 13, uniform parameter steps) or "profile" (arc-length velocity profile
    with a_max, omega_max and the robot's wheel-speed limit). dt: control period Δt in s."""

    law: Literal["paper", "profile"] = "paper"
    dt: Positive = 0.1
    v_max: Positive = 0.3
    a_max: Positive = 0.5
    omega_max: Annotated[Positive | None, OFF] = None


@dataclass(frozen=True, config=STRICT)
class ReferenceConfig:
    """feedforward: "consistent" (V_d, Ω_d that the exact step of eq. 2 turns into the next
    desired sample, docs/reference.md) or "paper" (eq. 13's chord speed and Ω_d = V_d κ of
    eqs. 14-15, as the paper writes them)."""

    feedforward: Literal["consistent", "paper"] = "consistent"


@dataclass(frozen=True, config=STRICT)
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
        if self.odometry and self.kind != "mujoco":
            raise ValueError("odometry: got true; expected kind = 'mujoco' (or odometry false)")


@dataclass(frozen=True, config=STRICT)
class Config:
    """The whole configuration; each field is a TOML key or section (docs/configuration.md).

    seed: the networks' initialisation. laps: laps of a closed path in a row (a training lap and
    a measured lap at least). cost_threshold: the NN cost E below which it counts as settled.
    budget: robot-steps a command may simulate (budget.py, docs/reliability.md). model: a
    model.json of `nnpid train`, for nn_pid_frozen (--model). sections: the sections of
    registered controllers that have no field here (see `section`)."""

    seed: NonNegativeInt = 0
    laps: Annotated[int, Field(ge=2)] = 2
    cost_threshold: Positive = 1e-6
    budget: Positive = BUDGET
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
    model: Annotated[str | None, OFF] = None
    sections: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        # Every network's teacher is the PID-TV of [pid_tv]: one sample controller, not two. A
        # network's teacher is None (taught by [pid_tv], `taught`) or [pid_tv] itself; another
        # one is refused, not replaced.
        for key in TAUGHT:
            teacher = getattr(self, key).teacher
            if teacher is not None and teacher != self.pid_tv:
                raise ValueError(f"{key}.teacher: got gains other than pid_tv; expected None "
                                 "(every network's teacher is [pid_tv])")  # fmt: skip

    def taught(self, key: str) -> Any:
        """The network section `key` (one of TAUGHT) with its teacher, [pid_tv]."""
        return replace(getattr(self, key), teacher=self.pid_tv)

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
        except ValidationError as exc:
            raise ValueError(f"{source}: {describe(exc, PathConfig, 'path')}") from None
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
        plant: MujocoPlant = _mujoco().make_mujoco_plant(
            name, self.robot, self.physics, self.plant.odometry
        )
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


def load_config(path: Path | None = None) -> Config:
    """Read a TOML file into a validated :class:`Config` (None: the paper's defaults).

    Raises ValueError("FILE: [section] key: what is wrong; expected …")."""
    if path is None:
        return Config()
    try:
        table = tomllib.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ValueError(f"{path}: no such file") from None
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise ValueError(f"{path}: {exc}") from None
    try:
        config = from_table(table)
        # [path] points are checked here, so that their errors name the file (a recording's
        # duplicates are dropped once, with their notice)
        if config.path.points is not None and config.path.times is None:
            points = tuple(map(tuple, config.points().tolist()))
            config = replace(config, path=replace(config.path, points=points))
        elif config.path.points is not None:  # a timed path keeps its stops for the timing
            config.points()
    except ValueError as exc:
        raise ValueError(f"{path}: {exc}") from None
    return config


def from_table(table: dict[str, Any]) -> Config:
    """A TOML document (a dict of tomllib's) as a Config, validated by pydantic in JSON mode (a
    TOML array is a tuple, a table a section); ValueError("[section] key: …") if it is not one.

    The file's shape: [reference] fills `reference_config`, [nn_pid] and [nn_pid_paper] change
    their variant's defaults (online_variant, paper_variant), a registered controller's own
    section fills `sections`, and no table sets a network's `teacher` ([pid_tv] teaches)."""
    table = dict(table)
    sections: dict[str, object] = {}
    for key, params in extra_sections().items():
        if key in table:
            sections[key] = _validate(params, table.pop(key), key)
    for key in TAUGHT:
        if isinstance(table.get(key), dict) and "teacher" in table[key]:
            raise ValueError(f"[{key}] teacher: unknown key; every network's teacher is [pid_tv]")
    for key, variant in VARIANTS.items():
        if isinstance(table.get(key), dict):
            base = variant()
            table[key] = {f.name: getattr(base, f.name) for f in fields(base)} | table[key]
    for key in (*TOML_NAMES, *NOT_KEYS):
        if key in table:  # a field's name, not a key of the file
            raise ValueError(f"{key}: unknown key; expected one of {', '.join(_keys())}")
    for name, key in TOML_NAMES.items():
        if key in table:
            table[name] = table.pop(key)
    config = _validate(Config, table, "", also=tuple(extra_sections()))
    return replace(config, sections=sections) if sections else config


def _keys() -> list[str]:
    """The top-level keys and sections of a file."""
    names = [TOML_NAMES.get(f.name, f.name) for f in fields(Config) if f.name not in NOT_KEYS]
    return sorted([*names, *extra_sections()])


def _validate(cls: type[T], value: Any, prefix: str, also: tuple[str, ...] = ()) -> T:
    """`value` (from TOML) as an instance of the dataclass `cls`; errors as describe's line."""
    try:
        return TypeAdapter(cls).validate_json(json.dumps(value, default=str))
    except ValidationError as exc:
        raise ValueError(describe(exc, root=cls, prefix=prefix, renamed=TOML_NAMES,
                                  hidden=NOT_KEYS, also=also)) from None  # fmt: skip
