"""The DDMR as a MuJoCo model: physical parameters and the MJCF generated from a :class:`Robot`.

Frames follow REP-103 and :mod:`nnpid.robot`: the chassis body's origin is the midpoint of the
wheel axle at axle height r, x forward, y left, z up. The driven wheels sit at y = ±L/2 (left =
+y) on hinge joints about the chassis y axis, so that a positive wheel angle rolls the robot
forward and eq. (1) holds with the joint velocities as (ω_left, ω_right). A passive caster (a
low-friction sphere fixed to the chassis, i.e. a ball caster) carries the rest of the weight
behind the axle. docs/mujoco.md explains every default.
"""

from __future__ import annotations

from typing import Annotated

from pydantic.dataclasses import dataclass

from nnpid.robot import Robot
from nnpid.validation import OFF, STRICT, NonNegative, Positive, Positive3

# Names shared with nnpid.plants.mujoco (the plant looks its joints and actuators up by name).
CHASSIS = "chassis"
PAYLOAD = "payload"
ROOT_JOINT = "root"
WHEELS = ("left_wheel", "right_wheel")

MAX_TIMESTEP = 0.01  # s; the model is tuned for 1-2 ms


@dataclass(frozen=True, config=STRICT)
class PhysicsParams:
    """Physical parameters of the simulated robot, SI units (defaults in docs/mujoco.md).

    chassis_mass: kg, the chassis body without wheels or payload.
    chassis_inertia: principal moments (I_xx, I_yy, I_zz) in kg·m² of the chassis about its
        centre of mass, along the chassis axes; None: those of a uniform box of chassis_size.
    chassis_size: (length, width, height) in m of the chassis box (its collision shape and looks).
    chassis_offset: x in m of the box centre (the chassis' centre of mass) relative to the axle;
        it lies strictly between the axle and the caster, so that the robot stands on three points.
    ground_clearance: m, height of the box's underside above the floor.
    wheel_mass: kg per driven wheel (a uniform disc of radius r).  wheel_width: m.
    caster_radius: m, the caster ball.  caster_offset: x in m of its centre relative to the axle.
    friction: sliding friction coefficient μ between the driven wheels and the floor.
    caster_friction: sliding friction coefficient between the caster ball and the floor.
    servo_gain: k_v of the wheel velocity servos in N·m·s/rad (torque = k_v (ω_cmd − ω)).
    servo_force_limit: N·m, the servos' torque limit (the motor's stall torque at the wheel).
    timestep: s, the physics step; the control period must be a whole multiple of it.
    contact_timeconst: s, time constant of the soft contacts (MuJoCo solref), >= 2 timesteps.
    payload_mass: kg, an extra box on top of the chassis, centred over its centre of mass.

    Every number must be finite; masses, lengths, coefficients, gains and times must be > 0,
    except payload_mass and caster_friction (>= 0) and the two offsets (signed), as their types
    say (validation.py); a bad value raises ValueError naming the field.
    """

    chassis_mass: Positive = 2.5
    chassis_inertia: Annotated[Positive3 | None, OFF] = None
    chassis_size: Positive3 = (0.30, 0.22, 0.08)
    chassis_offset: float = -0.03
    ground_clearance: Positive = 0.02
    wheel_mass: Positive = 0.15
    wheel_width: Positive = 0.025
    caster_radius: Positive = 0.015
    caster_offset: float = -0.17
    friction: Positive = 1.0
    caster_friction: NonNegative = 0.01
    servo_gain: Positive = 0.5
    servo_force_limit: Positive = 0.4
    timestep: Positive = 0.001
    contact_timeconst: Positive = 0.005
    payload_mass: NonNegative = 0.0

    def __post_init__(self) -> None:
        if self.chassis_inertia is not None:
            a, b, c = sorted(self.chassis_inertia)
            if a + b < c:
                raise ValueError(f"chassis_inertia: got {self.chassis_inertia!r}; expected moments "
                                 "that satisfy the triangle inequality (each <= the sum of the "
                                 "other two)")  # fmt: skip
        if self.timestep > MAX_TIMESTEP:
            raise ValueError(f"timestep: got {self.timestep!r}; expected at most {MAX_TIMESTEP} s")
        if self.contact_timeconst < 2 * self.timestep:
            raise ValueError(f"contact_timeconst: got {self.contact_timeconst!r}; expected at "
                             f"least 2 timesteps ({2 * self.timestep!r} s)")  # fmt: skip
        com, caster = self.chassis_offset, self.caster_offset
        if not (caster != 0 and 0 < com / caster < 1):
            raise ValueError(f"chassis_offset: got {com!r}; expected strictly between the axle (0) "
                             f"and the caster (caster_offset = {caster!r})")  # fmt: skip

    @property
    def total_mass(self) -> float:
        """Mass of the whole robot in kg (chassis, both wheels and payload)."""
        return self.chassis_mass + 2 * self.wheel_mass + self.payload_mass

    def inertia(self) -> tuple[float, float, float]:
        """The chassis' principal moments in kg·m²: chassis_inertia, or the uniform box's."""
        if self.chassis_inertia is not None:
            ixx, iyy, izz = (float(x) for x in self.chassis_inertia)
            return (ixx, iyy, izz)
        length, width, height = self.chassis_size
        m = self.chassis_mass / 12
        return (m * (width**2 + height**2), m * (length**2 + height**2), m * (length**2 + width**2))


def _vec(*values: float) -> str:
    return " ".join(f"{v:.9g}" for v in values)


def _contact(friction: float, p: PhysicsParams) -> str:
    """Attributes of a geom that meets the floor: its friction wins (priority) over the floor's."""
    return f'friction="{friction:.9g} 0 0" priority="1" solref="{p.contact_timeconst:.9g} 1"'


def _wheel(name: str, side: float, robot: Robot, p: PhysicsParams) -> str:
    """A driven wheel: a disc (inertia, looks) and a sphere of radius r that meets the floor.

    The sphere touches a flat floor at the single point under the axle, the point contact of the
    kinematic model; a cylinder touches along a line, which MuJoCo resolves into contacts at
    its rims that scrub when the robot turns (docs/mujoco.md).
    """
    r = robot.wheel_radius
    return f"""
      <body name="{name}" pos="{_vec(0, side * robot.track_width / 2, 0)}">
        <joint name="{name}" type="hinge" axis="0 1 0"/>
        <geom name="{name}" type="cylinder" size="{_vec(r, p.wheel_width / 2)}" zaxis="0 1 0"
              mass="{p.wheel_mass:.9g}" contype="0" conaffinity="0" rgba="0.1 0.1 0.1 1"/>
        <geom name="{name}_tyre" type="sphere" size="{r:.9g}" mass="0" group="3"
              {_contact(p.friction, p)}/>
      </body>"""


def _caster(robot: Robot, p: PhysicsParams) -> str:
    pos = _vec(p.caster_offset, 0, -robot.wheel_radius + p.caster_radius)
    return f"""
      <geom name="caster" type="sphere" size="{p.caster_radius:.9g}" pos="{pos}" mass="0"
            {_contact(p.caster_friction, p)}/>"""


def _chassis(robot: Robot, p: PhysicsParams) -> str:
    """The chassis' inertia and box and, if any, the payload: a box welded on top of it."""
    length, width, height = p.chassis_size
    bottom = -robot.wheel_radius + p.ground_clearance  # underside, relative to the axle
    centre = (p.chassis_offset, 0, bottom + height / 2)
    xml = f"""
      <inertial pos="{_vec(*centre)}" mass="{p.chassis_mass:.9g}"
                diaginertia="{_vec(*p.inertia())}"/>
      <geom name="{CHASSIS}" type="box" size="{_vec(length / 2, width / 2, height / 2)}"
            pos="{_vec(*centre)}" mass="0" rgba="0.2 0.4 0.8 1"/>"""
    if p.payload_mass > 0:
        half = (length / 4, width / 4, 0.02)
        xml += f"""
      <body name="{PAYLOAD}" pos="{_vec(p.chassis_offset, 0, bottom + height + half[2])}">
        <geom name="{PAYLOAD}" type="box" size="{_vec(*half)}" mass="{p.payload_mass:.9g}"
              contype="0" conaffinity="0" rgba="0.8 0.5 0.1 1"/>
      </body>"""
    return xml


def _servo(name: str, p: PhysicsParams) -> str:
    limit = _vec(-p.servo_force_limit, p.servo_force_limit)
    return f"""
    <velocity name="{name}" joint="{name}" kv="{p.servo_gain:.9g}" forcerange="{limit}"/>"""


def build_mjcf(robot: Robot, params: PhysicsParams) -> str:
    """The MJCF of one robot on a flat floor: chassis on a free joint, two velocity-servoed wheels.

    The servos turn the wheel joints at the commanded speeds of eq. (1) (torque k_v (ω_cmd − ω),
    clipped to ±servo_force_limit); the integrator is implicitfast, which treats the servos'
    velocity feedback implicitly and stays stable for stiff gains. Contacts between the chassis
    and the wheels (and between the two wheels) are excluded, so the chassis box may overlap
    the wheels of a narrow robot without consequence.
    """
    p = params
    left, right = WHEELS
    body = _chassis(robot, p) + _caster(robot, p)
    body += _wheel(left, 1, robot, p) + _wheel(right, -1, robot, p)
    return f"""<mujoco model="nnpid_ddmr">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{p.timestep:.9g}" integrator="implicitfast"/>
  <worldbody>
    <geom name="floor" type="plane" size="0 0 1" friction="0 0 0" rgba="0.85 0.85 0.8 1"/>
    <body name="{CHASSIS}" pos="{_vec(0, 0, robot.wheel_radius)}">
      <freejoint name="{ROOT_JOINT}"/>{body}
    </body>
  </worldbody>
  <contact>
    <exclude body1="{CHASSIS}" body2="{left}"/>
    <exclude body1="{CHASSIS}" body2="{right}"/>
    <exclude body1="{left}" body2="{right}"/>
  </contact>
  <actuator>{_servo(left, p)}{_servo(right, p)}
  </actuator>
</mujoco>
"""
