"""A recording as ROS 2 messages, through the `rosbags` library (no ROS installation needed).

Written (one message per control step k, stamped with the simulated time t_k; REP-105 frames):
  /odom           nav_msgs/Odometry: pose of base_link in odom; twist = the realised body velocity
  /tf             tf2_msgs/TFMessage: the same pose as the transform odom -> base_link
  /cmd_vel        geometry_msgs/Twist: the command (V, Ω) held from t_k to t_k+1
  /desired_pose   geometry_msgs/PoseStamped: the reference pose (x_d, y_d, θ_d) in odom
  /desired_twist  geometry_msgs/TwistStamped: the feedforward (V_d, Ω_d)
  /plan           nav_msgs/Path, once at t_0: every reference pose, each stamped with its time
Read: the /odom samples are the time base; every other topic is sampled at each /odom stamp as
the latest message at or before it (zero-order hold). The reference comes from /desired_pose
or, without it, from the last /plan linearly interpolated in its poses' stamps; the feedforward
from /desired_twist or, without it, from the desired poses (eqs. 13-14, trajectory/reference.py).
"""

from __future__ import annotations

import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError, StoragePlugin, Writer
from rosbags.serde import SerdeError
from rosbags.typesys import Stores, TypesysError, get_typestore

from nnpid.recording.recording import Recording, RecordingError, check_stamps
from nnpid.recording.topics import Topics
from nnpid.trajectory.points import Waypoints
from nnpid.trajectory.reference import consistent_feedforward

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)
ODOM, BASE = "odom", "base_link"  # REP-105 frame names
T = TYPESTORE.types
ODOMETRY, PATH, TF = "nav_msgs/msg/Odometry", "nav_msgs/msg/Path", "tf2_msgs/msg/TFMessage"
TWIST, TWIST_STAMPED = "geometry_msgs/msg/Twist", "geometry_msgs/msg/TwistStamped"
POSE_STAMPED = "geometry_msgs/msg/PoseStamped"


def _ns(t: float) -> int:
    return int(round(t * 1e9))


def _header(ns: int, frame: str) -> Any:
    sec, nanosec = divmod(ns, 10**9)
    return T["std_msgs/msg/Header"](
        T["builtin_interfaces/msg/Time"](sec=sec, nanosec=nanosec), frame
    )


def _quaternion(theta: float) -> Any:
    return T["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=np.sin(theta / 2), w=np.cos(theta / 2))


def _pose(x: float, y: float, theta: float) -> Any:
    return T["geometry_msgs/msg/Pose"](
        T["geometry_msgs/msg/Point"](x=x, y=y, z=0.0), _quaternion(theta)
    )


def _twist(v: float, omega: float) -> Any:
    vector = T["geometry_msgs/msg/Vector3"]
    return T[TWIST](linear=vector(x=v, y=0.0, z=0.0), angular=vector(x=0.0, y=0.0, z=omega))


def _messages(rec: Recording, twist: np.ndarray) -> Iterator[tuple[str, int, Any]]:
    """(topic key, stamp in ns, message) in time order."""
    ns = [_ns(t) for t in rec.t.tolist()]
    desired = zip(ns, rec.pose_d.tolist(), strict=True)
    plan = [T[POSE_STAMPED](_header(n, ODOM), _pose(*q)) for n, q in desired]
    yield "plan", ns[0], T[PATH](_header(ns[0], ODOM), plan)
    cov = np.zeros(36)
    for k, n in enumerate(ns):
        x, y, theta = rec.pose[k].tolist()
        yield "odom", n, T[ODOMETRY](
            _header(n, ODOM), BASE,
            T["geometry_msgs/msg/PoseWithCovariance"](_pose(x, y, theta), cov),
            T["geometry_msgs/msg/TwistWithCovariance"](_twist(*twist[k].tolist()), cov),
        )  # fmt: skip
        vector = T["geometry_msgs/msg/Vector3"](x=x, y=y, z=0.0)
        transform = T["geometry_msgs/msg/Transform"](vector, _quaternion(theta))
        stamped = T["geometry_msgs/msg/TransformStamped"](_header(n, ODOM), BASE, transform)
        yield "tf", n, T[TF]([stamped])
        yield "cmd_vel", n, _twist(float(rec.v[k]), float(rec.omega[k]))
        yield "desired_pose", n, plan[k]
        feedforward = _twist(float(rec.v_d[k]), float(rec.omega_d[k]))
        yield "desired_twist", n, T[TWIST_STAMPED](_header(n, BASE), feedforward)


TYPES = {"odom": ODOMETRY, "tf": TF, "cmd_vel": TWIST, "desired_pose": POSE_STAMPED,
         "desired_twist": TWIST_STAMPED, "plan": PATH}  # fmt: skip


def write_bag(path: Path, rec: Recording, topics: Topics, twist: np.ndarray | None = None) -> Path:
    """Write `rec` as a rosbag2 folder `path` (which must not exist) with MCAP storage.

    twist: (K, 2) realised body velocity (V, Ω) for /odom's twist (default: zero, unknown).
    Returns the MCAP file inside the folder (a single-file recording Foxglove opens).
    """
    twist = np.zeros((rec.n_samples, 2)) if twist is None else np.asarray(twist, dtype=float)
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {
            key: writer.add_connection(getattr(topics, key), msgtype, typestore=TYPESTORE)
            for key, msgtype in TYPES.items()
        }
        for key, ns, message in _messages(rec, twist):
            writer.write(connections[key], ns, TYPESTORE.serialize_cdr(message, TYPES[key]))
    return path / f"{path.name}.mcap"


@dataclass
class _Stream:
    """The messages of one topic: stamps in ns and the messages themselves."""

    topic: str
    ns: np.ndarray
    messages: list[Any]

    def at(self, ns: np.ndarray) -> list[Any]:
        """The latest message at or before each of the stamps `ns` (all after the first)."""
        return [self.messages[i] for i in np.searchsorted(self.ns, ns, side="right") - 1]


def _stamp(header: Any) -> int:
    return int(header.stamp.sec) * 10**9 + int(header.stamp.nanosec)


def _yaw(q: Any) -> float:
    return float(np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y * q.y + q.z * q.z)))


def _read_streams(path: Path, topics: Topics) -> dict[str, _Stream]:
    wanted = {getattr(topics, key): key for key in TYPES if key != "tf"}
    accepted = {**TYPES, "cmd_vel": (TWIST, TWIST_STAMPED)}
    streams: dict[str, _Stream] = {}
    try:
        with AnyReader([path], default_typestore=TYPESTORE) as reader:
            present = sorted({c.topic for c in reader.connections})
            for c in reader.connections:
                key = wanted.get(c.topic)
                if key is not None and c.msgtype not in accepted[key]:
                    raise ValueError(f"{path}: topic {c.topic}: type {c.msgtype}, expected "
                                     f"{' or '.join(np.atleast_1d(accepted[key]))}")  # fmt: skip
            raw: dict[str, list[tuple[int, Any]]] = {}
            conns = [c for c in reader.connections if c.topic in wanted]
            for c, ns, data in reader.messages(connections=conns):
                message = reader.deserialize(data, c.msgtype)
                header = getattr(message, "header", None)
                raw.setdefault(wanted[c.topic], []).append(
                    (ns if header is None else _stamp(header), message)
                )
    except (AnyReaderError, ReaderError, SerdeError, TypesysError, struct.error,
            OSError, KeyError, IndexError, AssertionError) as exc:  # fmt: skip
        raise ValueError(f"{path}: not a readable ROS 2 bag or MCAP file ({exc})") from None
    for key, items in raw.items():
        streams[key] = _Stream(getattr(topics, key), np.array([n for n, _ in items]),
                               [m for _, m in items])  # fmt: skip
    for key in ("odom", "cmd_vel"):
        if key not in streams:
            raise ValueError(f"{path}: topic {getattr(topics, key)}: missing (the file has "
                             f"{', '.join(present) or 'no topics'})")  # fmt: skip
    if "desired_pose" not in streams and "plan" not in streams:
        raise ValueError(f"{path}: topic {topics.desired_pose} (or {topics.plan}): missing "
                         f"(the file has {', '.join(present)})")  # fmt: skip
    return streams


def read_bag(path: Path, topics: Topics) -> Recording:
    """The recording in a rosbag2 folder or MCAP/db3 file; a bad one raises a one-line ValueError
    naming the file and the topic."""
    streams = _read_streams(path, topics)
    for key in ("odom", "cmd_vel", "desired_pose", "desired_twist"):
        if key in streams:
            _check(path, streams[key], streams[key].ns / 1e9)
    odom = streams["odom"]
    reference = streams.get("desired_pose")
    plan = None
    if reference is None:
        plan = streams["plan"].messages[-1]
        plan_ns = np.array([_stamp(p.header) for p in plan.poses], dtype=np.int64)
        _check(path, streams["plan"], plan_ns / 1e9, " of the last message's poses")
    # The samples: /odom stamps inside the span every topic covers.
    start = max(s.ns[0] for key, s in streams.items() if key != "plan")
    stop = odom.ns[-1] if plan is None else min(odom.ns[-1], plan_ns[-1])
    if plan is not None:
        start = max(start, plan_ns[0])
    ns = odom.ns[(odom.ns >= start) & (odom.ns <= stop)]
    t = ns / 1e9
    _check(path, odom, t, " overlapping the other topics")
    poses = [m.pose.pose for m in odom.at(ns)]
    cmds = [getattr(m, "twist", m) for m in streams["cmd_vel"].at(ns)]
    columns = {
        "t": t,
        "x": np.array([p.position.x for p in poses]),
        "y": np.array([p.position.y for p in poses]),
        "theta": np.array([_yaw(p.orientation) for p in poses]),
        "v": np.array([c.linear.x for c in cmds]),
        "omega": np.array([c.angular.z for c in cmds]),
    }
    if reference is not None:
        desired = [m.pose for m in reference.at(ns)]
        xy_d = np.array([[p.position.x, p.position.y] for p in desired])
        theta_d = np.unwrap([_yaw(p.orientation) for p in desired])
    else:
        assert plan is not None
        along = (plan_ns - plan_ns[0]) / 1e9
        at = (ns - plan_ns[0]) / 1e9
        xy = np.array([[p.pose.position.x, p.pose.position.y] for p in plan.poses])
        yaw = np.unwrap([_yaw(p.pose.orientation) for p in plan.poses])
        xy_d = np.column_stack([np.interp(at, along, xy[:, 0]), np.interp(at, along, xy[:, 1])])
        theta_d = np.interp(at, along, yaw)
    columns.update(x_d=xy_d[:, 0], y_d=xy_d[:, 1], theta_d=theta_d)
    if "desired_twist" in streams:
        feedforward = [m.twist for m in streams["desired_twist"].at(ns)]
        columns["v_d"] = np.array([f.linear.x for f in feedforward])
        columns["omega_d"] = np.array([f.angular.z for f in feedforward])
    else:
        columns["v_d"], columns["omega_d"] = consistent_feedforward(xy_d, theta_d, np.diff(t))
    pose_source = reference or streams["plan"]
    twist_source = streams.get("desired_twist", pose_source)
    topic = {"t": odom, "x": odom, "y": odom, "theta": odom, "v": streams["cmd_vel"],
             "omega": streams["cmd_vel"], "x_d": pose_source, "y_d": pose_source,
             "theta_d": pose_source, "v_d": twist_source, "omega_d": twist_source}  # fmt: skip
    try:
        return Recording.from_columns(columns)
    except RecordingError as exc:
        raise ValueError(f"{path}: topic {topic[exc.signal].topic}: {exc.problem}") from None


def _check(path: Path, stream: _Stream, t: np.ndarray, what: str = "") -> None:
    try:
        check_stamps("t", t)
    except RecordingError as exc:
        raise ValueError(f"{path}: topic {stream.topic}{what}: {exc.problem}") from None


PATH_TYPES = (PATH, ODOMETRY, POSE_STAMPED)


def read_bag_path(path: Path, topic: str | None = None) -> Waypoints:
    """The path in a bag (`--points FILE.mcap`): the last nav_msgs/Path on `topic`, timed by
    its poses' stamps when they strictly increase (as nnpid's /plan; a planner's plan, stamped
    alike, is untimed), or the positions of every nav_msgs/Odometry or geometry_msgs/PoseStamped
    message on `topic`, timed by their header stamps. topic None: /plan, else /odom."""
    try:
        with AnyReader([path], default_typestore=TYPESTORE) as reader:
            present = {c.topic: c.msgtype for c in reader.connections}
            if topic is None:
                topic = next((n for n in ("/plan", "/odom") if n in present), "/plan or /odom")
            if topic not in present:
                raise ValueError(f"{path}: topic {topic}: missing (the file has "
                                 f"{', '.join(sorted(present)) or 'no topics'})")  # fmt: skip
            if present[topic] not in PATH_TYPES:
                raise ValueError(f"{path}: topic {topic}: type {present[topic]}, expected "
                                 f"{' or '.join(PATH_TYPES)}")  # fmt: skip
            conns = [c for c in reader.connections if c.topic == topic]
            messages: list[Any] = [
                reader.deserialize(d, c.msgtype) for c, _, d in reader.messages(conns)
            ]
    except (AnyReaderError, ReaderError, SerdeError, TypesysError, struct.error,
            OSError, KeyError, IndexError, AssertionError) as exc:  # fmt: skip
        raise ValueError(f"{path}: not a readable ROS 2 bag or MCAP file ({exc})") from None
    if not messages:
        raise ValueError(f"{path}: topic {topic}: no messages")
    if present[topic] == PATH:
        stamped = messages[-1].poses
        if not stamped:
            raise ValueError(f"{path}: topic {topic}: the last message has no poses")
    else:
        stamped = messages
    poses = [getattr(m.pose, "pose", m.pose) for m in stamped]  # Odometry: pose.pose
    points = np.array([[p.position.x, p.position.y] for p in poses], dtype=float)
    times = np.array([_stamp(m.header) for m in stamped], dtype=np.int64)
    if present[topic] == PATH and not np.all(np.diff(times) > 0):
        return Waypoints(points)
    _check(path, _Stream(topic, times, []), times / 1e9)
    return Waypoints(points, (times - times[0]) / 1e9)
