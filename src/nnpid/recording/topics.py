"""The ROS 2 topic names of a recording (defaults: Nav2's and REP-105's)."""

from __future__ import annotations

from dataclasses import dataclass, fields, replace


@dataclass(frozen=True)
class Topics:
    """odom: nav_msgs/Odometry (pose of base_link in odom). cmd_vel: geometry_msgs/Twist or
    TwistStamped (the command). plan: nav_msgs/Path (the reference, each pose stamped with its
    time). desired_pose: geometry_msgs/PoseStamped, the reference pose at each control step.
    desired_twist: geometry_msgs/TwistStamped, the feedforward (V_d, Ω_d). tf: tf2_msgs/TFMessage.
    """

    odom: str = "/odom"
    cmd_vel: str = "/cmd_vel"
    plan: str = "/plan"
    desired_pose: str = "/desired_pose"
    desired_twist: str = "/desired_twist"
    tf: str = "/tf"

    def __post_init__(self) -> None:
        names = [getattr(self, f.name) for f in fields(self)]
        for f, name in zip(fields(self), names, strict=True):
            if not name.startswith("/") or any(c.isspace() for c in name):
                raise ValueError(f"topic {f.name}: {name!r} is not a topic name like /odom")
        if len(set(names)) != len(names):
            raise ValueError(f"topics must differ, got {', '.join(names)}")

    @staticmethod
    def parse(items: list[str]) -> Topics:
        """Topics from command-line items KEY=/NAME, e.g. ["odom=/robot/odom"]."""
        topics = Topics()
        valid = [f.name for f in fields(Topics)]
        for item in items:
            key, sep, name = item.partition("=")
            if not sep or key not in valid:
                raise ValueError(f"--topic {item!r}: expected KEY=/NAME with KEY one of "
                                 f"{', '.join(valid)}")  # fmt: skip
            topics = replace(topics, **{key: name})
        return topics
