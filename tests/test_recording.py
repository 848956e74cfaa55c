"""Recordings: CSV and ROS 2 (MCAP) round trips, an independent MCAP reader, every bad input."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest
from conftest import circle_reference
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.highlevel import AnyReader
from rosbags.rosbag2 import StoragePlugin, Writer

from nnpid.cli import main
from nnpid.config import Config
from nnpid.controllers.pid_tv import PidTv
from nnpid.errors import wrap_angle
from nnpid.experiment import run_experiment
from nnpid.learning.dataset import Labelled
from nnpid.plants.kinematic import KinematicPlant
from nnpid.recording import (
    Recording,
    RecordingError,
    Topics,
    read_path,
    read_recording,
    write_recording,
)
from nnpid.recording import bag as rosbag
from nnpid.recording.pairs import SEGMENT_S, training_pairs
from nnpid.recording.recording import SIGNALS, from_run
from nnpid.recording.table import COLUMNS
from nnpid.robot import Robot
from nnpid.sim import Run, simulate
from nnpid.trajectory.points import read_points
from nnpid.trajectory.reference import consistent_feedforward

NS = 1e-9  # ROS 2 time stamps are integer nanoseconds


@pytest.fixture(scope="module")
def run() -> Run:
    """PID-TV driving 40 samples of a circle from 5 cm and 0.1 rad off, so that nothing is zero."""
    ref = circle_reference(laps=0.2)
    start = ref.pose[0] + np.array([0.05, -0.03, 0.1])
    return simulate(PidTv(), KinematicPlant(), ref, initial_pose=start)


def twist_of(run: Run) -> np.ndarray:
    return np.column_stack(Robot().body_velocity(run.wheel))


def assert_same(a: Recording, b: Recording, t_tol: float = 0.0, angle_tol: float = 0.0) -> None:
    ca, cb = a.columns(), b.columns()
    np.testing.assert_allclose(cb["t"], ca["t"], rtol=0, atol=t_tol)
    for name in SIGNALS[1:]:
        if name.startswith("theta"):  # a quaternion holds the heading modulo 2π
            np.testing.assert_allclose(wrap_angle(cb[name] - ca[name]), 0, atol=angle_tol)
        else:
            np.testing.assert_array_equal(cb[name], ca[name], err_msg=name)


def test_csv_round_trip_is_bit_exact(run: Run, tmp_path: Path) -> None:
    rec = from_run(run)
    write_recording(tmp_path / "r.csv", rec)
    header = (tmp_path / "r.csv").read_text().splitlines()[0]
    assert header == ",".join(COLUMNS[s] for s in SIGNALS)
    assert_same(rec, read_recording(tmp_path / "r.csv"))


def test_csv_accepts_plain_names_any_order_and_semicolons(run: Run, tmp_path: Path) -> None:
    rec = from_run(run)
    columns = rec.columns()
    names = list(reversed(SIGNALS)) + ["note"]
    rows = [";".join(n.upper() if n == "t" else n for n in names)]
    rows += [
        ";".join([*(repr(float(columns[n][k])) for n in names[:-1]), "x"])
        for k in range(len(rec.t))
    ]
    (tmp_path / "plain.csv").write_text("\n".join(rows) + "\n")
    assert_same(rec, read_recording(tmp_path / "plain.csv"))


def test_mcap_round_trip_through_rosbags(run: Run, tmp_path: Path) -> None:
    rec = from_run(run)
    write_recording(tmp_path / "r.mcap", rec, twist=twist_of(run))
    assert [p.name for p in tmp_path.iterdir()] == ["r.mcap"]  # no temporary left behind
    back = read_recording(tmp_path / "r.mcap")
    # t: rounded to the nanosecond; θ: through a quaternion; everything else exactly.
    assert_same(rec, back, t_tol=NS, angle_tol=1e-12)


def decoded(path: Path) -> dict[str, list[tuple[int, object, str]]]:
    """Every message by topic, decoded by Foxglove's own MCAP libraries from the file's schemas."""
    topics: dict[str, list[tuple[int, object, str]]] = {}
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        for schema, channel, message, value in reader.iter_decoded_messages():
            assert schema is not None and schema.encoding == "ros2msg"
            topics.setdefault(channel.topic, []).append((message.log_time, value, schema.name))
    return topics


def yaw(q) -> np.ndarray:
    return np.arctan2(2 * (q.w * q.z + q.x * q.y), 1 - 2 * (q.y**2 + q.z**2))


def test_every_message_type_as_foxglove_reads_it(run: Run, tmp_path: Path) -> None:
    """Each topic's type, frames (REP-105), stamps (simulated time) and values, one by one."""
    rec = from_run(run)
    twist = twist_of(run)
    write_recording(tmp_path / "r.mcap", rec, twist=twist)
    topics = decoded(tmp_path / "r.mcap")
    types = {topic: {m[2] for m in messages} for topic, messages in topics.items()}
    assert types == {
        "/odom": {"nav_msgs/msg/Odometry"}, "/tf": {"tf2_msgs/msg/TFMessage"},
        "/cmd_vel": {"geometry_msgs/msg/Twist"}, "/plan": {"nav_msgs/msg/Path"},
        "/desired_pose": {"geometry_msgs/msg/PoseStamped"},
        "/desired_twist": {"geometry_msgs/msg/TwistStamped"},
    }  # fmt: skip
    ns = np.round(rec.t * 1e9).astype(np.int64)
    stamp = lambda h: h.stamp.sec * 10**9 + h.stamp.nanosec  # noqa: E731
    for topic in ("/odom", "/tf", "/cmd_vel", "/desired_pose", "/desired_twist"):
        np.testing.assert_array_equal([m[0] for m in topics[topic]], ns)
    odom = [m[1] for m in topics["/odom"]]
    assert {(o.header.frame_id, o.child_frame_id) for o in odom} == {("odom", "base_link")}
    np.testing.assert_array_equal([stamp(o.header) for o in odom], ns)
    np.testing.assert_array_equal([o.pose.pose.position.x for o in odom], rec.pose[:, 0])
    np.testing.assert_array_equal([o.pose.pose.position.y for o in odom], rec.pose[:, 1])
    theta = [yaw(o.pose.pose.orientation) for o in odom]
    np.testing.assert_allclose(wrap_angle(theta - rec.pose[:, 2]), 0, atol=1e-12)
    np.testing.assert_array_equal([o.twist.twist.linear.x for o in odom], twist[:, 0])
    np.testing.assert_array_equal([o.twist.twist.angular.z for o in odom], twist[:, 1])
    tf = [m[1].transforms for m in topics["/tf"]]
    assert {len(t) for t in tf} == {1}
    assert {(t[0].header.frame_id, t[0].child_frame_id) for t in tf} == {("odom", "base_link")}
    np.testing.assert_array_equal([t[0].transform.translation.x for t in tf], rec.pose[:, 0])
    np.testing.assert_array_equal([t[0].transform.translation.y for t in tf], rec.pose[:, 1])
    np.testing.assert_allclose(
        wrap_angle([yaw(t[0].transform.rotation) for t in tf] - rec.pose[:, 2]), 0, atol=1e-12
    )
    cmd = [m[1] for m in topics["/cmd_vel"]]
    np.testing.assert_array_equal([c.linear.x for c in cmd], rec.v)
    np.testing.assert_array_equal([c.angular.z for c in cmd], rec.omega)
    (plan,) = [m[1] for m in topics["/plan"]]
    assert plan.header.frame_id == "odom" and stamp(plan.header) == ns[0]
    np.testing.assert_array_equal([stamp(p.header) for p in plan.poses], ns)
    for poses in (plan.poses, [m[1] for m in topics["/desired_pose"]]):
        assert {p.header.frame_id for p in poses} == {"odom"}
        np.testing.assert_array_equal([p.pose.position.x for p in poses], rec.pose_d[:, 0])
        np.testing.assert_array_equal([p.pose.position.y for p in poses], rec.pose_d[:, 1])
        theta_d = [yaw(p.pose.orientation) for p in poses]
        np.testing.assert_allclose(wrap_angle(theta_d - rec.pose_d[:, 2]), 0, atol=1e-12)
    feedforward = [m[1] for m in topics["/desired_twist"]]
    np.testing.assert_array_equal([f.twist.linear.x for f in feedforward], rec.v_d)
    np.testing.assert_array_equal([f.twist.angular.z for f in feedforward], rec.omega_d)


def test_the_reference_from_a_timed_plan_alone(run: Run, tmp_path: Path) -> None:
    """Without /desired_pose and /desired_twist: the pose from /plan, the feedforward derived."""
    rec = from_run(run)
    elsewhere = Topics(desired_pose="/other_pose", desired_twist="/other_twist")
    write_recording(tmp_path / "r.mcap", rec, topics=elsewhere)
    back = read_recording(tmp_path / "r.mcap")
    np.testing.assert_allclose(back.pose_d[:, :2], rec.pose_d[:, :2], rtol=0, atol=1e-15)
    np.testing.assert_allclose(wrap_angle(back.pose_d[:, 2] - rec.pose_d[:, 2]), 0, atol=1e-12)
    # The circle's reference is the exact-step feedforward of its poses (trajectory/reference.py).
    v_d, omega_d = consistent_feedforward(rec.pose_d[:, :2], rec.pose_d[:, 2], 0.1)
    np.testing.assert_allclose(rec.v_d, v_d, rtol=1e-12)
    np.testing.assert_allclose(back.v_d, rec.v_d, rtol=1e-6)
    np.testing.assert_allclose(back.omega_d, rec.omega_d, rtol=1e-6)


def test_renamed_topics_are_read_with_the_same_names(run: Run, tmp_path: Path) -> None:
    rec = from_run(run)
    topics = Topics.parse(["odom=/robot/odom", "cmd_vel=/robot/cmd_vel"])
    write_recording(tmp_path / "r.mcap", rec, topics=topics)
    assert_same(rec, read_recording(tmp_path / "r.mcap", topics), t_tol=NS, angle_tol=1e-12)
    assert main(["recording", str(tmp_path / "r.mcap"), "--topic", "odom=/robot/odom",
                 "--topic", "cmd_vel=/robot/cmd_vel"]) == 0  # fmt: skip
    assert main(["recording", str(tmp_path / "r.mcap")]) == 2


def test_a_ros2_bag_folder_with_sqlite_storage_is_read(run: Run, tmp_path: Path) -> None:
    rec = from_run(run)
    bag = tmp_path / "bag"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.SQLITE3) as writer:
        conns = {
            key: writer.add_connection(getattr(Topics(), key), kind, typestore=rosbag.TYPESTORE)
            for key, kind in rosbag.TYPES.items()
        }
        for key, ns, message in rosbag._messages(rec, np.zeros((rec.n_samples, 2))):
            writer.write(conns[key], ns, rosbag.TYPESTORE.serialize_cdr(message, rosbag.TYPES[key]))
    assert_same(rec, read_recording(bag), t_tol=NS, angle_tol=1e-12)


def test_track_record_writes_the_first_controllers_run(tmp_path: Path, capsys) -> None:
    csv = tmp_path / "s.csv"
    xs = np.linspace(0, 1.5, 5)
    csv.write_text("x,y\n" + "".join(f"{x},{0.3 * np.sin(2 * x)}\n" for x in xs))
    args = ["track", "--points", str(csv), "--controller", "kanayama,pid_tv", "--quiet"]
    for suffix in ("mcap", "csv"):
        record = tmp_path / f"run.{suffix}"
        assert main([*args, "--out", str(tmp_path / suffix), "--record", str(record)]) == 0
        expected = from_run(
            run_experiment(Config(), ("kanayama",), read_points(csv)).runs["kanayama"]
        )
        assert_same(expected, read_recording(record), t_tol=NS, angle_tol=1e-12)
    # Never over an existing file, never half-written: exit 2 before any simulation.
    before = record.read_bytes()
    assert main([*args, "--out", str(tmp_path / "again"), "--record", str(record)]) == 2
    assert "exists" in capsys.readouterr().err
    assert record.read_bytes() == before and not (tmp_path / "again").exists()
    assert main([*args, "--out", str(tmp_path / "x"), "--record", str(tmp_path / "r.bag")]) == 2


def write_raw(path: Path, messages: dict[str, list[tuple[int, object]]]) -> None:
    """A bag of hand-made messages, by topic key of Topics: [(log time in ns, message), ...]."""
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for key, items in messages.items():
            conn = writer.add_connection(
                getattr(Topics(), key), rosbag.TYPES[key], typestore=rosbag.TYPESTORE
            )
            for ns, message in items:
                writer.write(conn, ns, rosbag.TYPESTORE.serialize_cdr(message, rosbag.TYPES[key]))


def raw_messages(n: int = 20, dt: float = 0.1) -> dict[str, list[tuple[int, object]]]:
    """A straight drive at 0.2 m/s: /odom, /cmd_vel and /desired_pose, n samples each."""
    cov = np.zeros(36)
    T = rosbag.T
    out: dict[str, list[tuple[int, object]]] = {"odom": [], "cmd_vel": [], "desired_pose": []}
    for k in range(n):
        ns = rosbag._ns(k * dt)
        pose = rosbag._pose(0.02 * k, 0.01, 0.0)
        out["odom"].append((ns, T[rosbag.ODOMETRY](
            rosbag._header(ns, "odom"), "base_link",
            T["geometry_msgs/msg/PoseWithCovariance"](pose, cov),
            T["geometry_msgs/msg/TwistWithCovariance"](rosbag._twist(0.2, 0.0), cov),
        )))  # fmt: skip
        out["cmd_vel"].append((ns, rosbag._twist(0.2, 0.0)))
        desired = rosbag._pose(0.02 * k, 0.0, 0.0)
        out["desired_pose"].append(
            (ns, T[rosbag.POSE_STAMPED](rosbag._header(ns, "odom"), desired))
        )
    return out


def test_a_hand_made_bag_is_read(tmp_path: Path) -> None:
    write_raw(tmp_path / "b", raw_messages())
    rec = read_recording(tmp_path / "b")
    np.testing.assert_allclose(rec.t, np.arange(20) * 0.1, atol=NS)
    np.testing.assert_allclose(rec.v_d, 0.2, rtol=1e-12)  # derived: eq. 13 on a straight line
    np.testing.assert_array_equal(rec.omega_d, 0.0)


def _restamp(messages, key, k, ns):
    """Message k of topic `key` stamped at ns: its header, or its log time if it has none."""
    log_ns, message = messages[key][k]
    if hasattr(message, "header"):
        message.header.stamp.sec, message.header.stamp.nanosec = divmod(ns, 10**9)
    else:
        log_ns = ns
    messages[key][k] = (log_ns, message)


def _bad_bags():
    def missing_cmd_vel(m):
        del m["cmd_vel"]

    def missing_reference(m):
        del m["desired_pose"]

    def unsorted_odom(m):
        _restamp(m, "odom", 5, rosbag._ns(0.35))

    def repeated_cmd(m):
        _restamp(m, "cmd_vel", 4, rosbag._ns(0.3))

    def nan_odom(m):
        m["odom"][7][1].pose.pose.position.x = float("nan")

    def nan_cmd(m):
        m["cmd_vel"][3][1].angular.z = float("nan")

    def short(m):
        for key in m:
            m[key] = m[key][:6]

    def late_reference(m):  # 10 reference poses from 1.1 s on: only 9 /odom samples overlap
        m["desired_pose"] = m["desired_pose"][:10]
        for k in range(10):
            _restamp(m, "desired_pose", k, rosbag._ns(1.1 + 0.1 * k))

    return [
        ("missing /cmd_vel", missing_cmd_vel, "topic /cmd_vel: missing"),
        ("missing reference", missing_reference, "topic /desired_pose (or /plan): missing"),
        ("unsorted /odom", unsorted_odom, "topic /odom: time stamps not increasing"),
        ("repeated /cmd_vel", repeated_cmd, "topic /cmd_vel: time stamps repeated"),
        ("NaN pose", nan_odom, "topic /odom: nan at sample 7"),
        ("NaN command", nan_cmd, "topic /cmd_vel: nan at sample 3"),
        ("too short", short, "topic /odom: too short: 6 samples"),
        ("late reference", late_reference, "topic /odom overlapping the other topics: too short"),
    ]


@pytest.mark.parametrize(("label", "spoil", "match"), _bad_bags(), ids=[b[0] for b in _bad_bags()])
def test_bad_bag_is_one_line_exit_2(tmp_path: Path, capsys, label, spoil, match) -> None:
    messages = raw_messages()
    spoil(messages)
    bag = tmp_path / "bad"
    write_raw(bag, messages)
    assert main(["recording", str(bag)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {bag}: "), err
    assert match in err, err


def test_wrong_message_type_and_unreadable_files(tmp_path: Path, capsys) -> None:
    messages = raw_messages()
    messages["plan"] = messages.pop("desired_pose")  # PoseStamped on /plan
    bag = tmp_path / "typed"
    with Writer(bag, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        for key, kind in (("odom", rosbag.ODOMETRY), ("cmd_vel", rosbag.TWIST),
                          ("plan", rosbag.POSE_STAMPED)):  # fmt: skip
            conn = writer.add_connection(getattr(Topics(), key), kind, typestore=rosbag.TYPESTORE)
            for ns, message in messages[key]:
                writer.write(conn, ns, rosbag.TYPESTORE.serialize_cdr(message, kind))
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(b"\x89MCAP0\r\n not really")
    cases = [
        (bag, "topic /plan: type geometry_msgs/msg/PoseStamped, expected nav_msgs/msg/Path"),
        (garbage, "not a readable ROS 2 bag or MCAP file"),
        (tmp_path / "absent.mcap", "no such file"),
    ]
    for path, match in cases:
        assert main(["recording", str(path)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith(f"error: {path}: ") and match in err, err


def _bad_csvs():
    header = "t_s,x_m,y_m,theta_rad,v_mps,omega_radps,x_d_m,y_d_m,theta_d_rad,v_d_mps,omega_d_radps"
    rows = [f"{0.1 * k!r},{0.02 * k},0,0,0.2,0,{0.02 * k},0,0,0.2,0" for k in range(12)]

    def spoiled(k: int, column: int, value: str) -> list[str]:
        cells = rows[k].split(",")
        cells[column] = value
        return [header, *rows[:k], ",".join(cells), *rows[k + 1 :]]

    return [
        ("missing column", [header.replace(",v_mps", ""), *rows], "column v_mps (or v): missing"),
        ("NaN", spoiled(4, 4, "nan"), "column v_mps: nan at sample 4"),
        (
            "not a number",
            spoiled(4, 5, "fast"),
            "column omega_radps: line 6: 'fast' is not a number",
        ),
        ("repeated t", spoiled(3, 0, "0.2"), "column t_s: time stamps repeated"),
        ("unsorted t", spoiled(3, 0, "0.15"), "column t_s: time stamps not increasing"),
        ("too short", [header, *rows[:5]], "column t_s: too short: 5 samples"),
        ("ragged row", [header, *rows[:3], rows[3] + ",1", *rows[4:]], "line 5: 12 fields"),
        ("empty", [], "the file is empty"),
    ]


@pytest.mark.parametrize(("label", "lines", "match"), _bad_csvs(), ids=[c[0] for c in _bad_csvs()])
def test_bad_csv_is_one_line_exit_2(tmp_path: Path, capsys, label, lines, match) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("\n".join(lines) + "\n")
    assert main(["recording", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {path}: "), err
    assert match in err, err


def test_recording_validates_at_construction(run: Run) -> None:
    rec = from_run(run)
    n = rec.n_samples
    with pytest.raises(RecordingError, match=rf"recording\.omega: has {n - 1} samples, t has {n}"):
        Recording.from_columns({**rec.columns(), "omega": rec.omega[:-1]})
    with pytest.raises(RecordingError, match=r"recording\.pose: must have shape \(K, 3\)"):
        Recording(rec.t, rec.pose[:, :2], rec.v, rec.omega, rec.pose_d, rec.v_d, rec.omega_d)
    with pytest.raises(RecordingError, match=r"recording\.v_d: inf at sample 2"):
        v_d = rec.v_d.copy()
        v_d[2] = np.inf
        Recording(rec.t, rec.pose, rec.v, rec.omega, rec.pose_d, v_d, rec.omega_d)


def test_training_pairs_are_what_a_live_teacher_labels(tmp_path: Path) -> None:
    """Replayed along a PID-TV recording, the inputs and labels equal learning/dataset.py's
    live labelling (the teacher driving, no noise) on the same states."""
    config = Config()
    ref = circle_reference(laps=0.5)
    start = ref.pose[0] + np.array([0.08, -0.05, 0.15])
    live = simulate(Labelled(config, None, (0.0, 0.0)), KinematicPlant(), ref, initial_pose=start)
    write_recording(tmp_path / "r.mcap", from_run(live))
    pairs = training_pairs(read_recording(tmp_path / "r.mcap"), config.pid_tv)
    assert len(pairs) == ref.n_samples
    # Only rounding: t to the nanosecond, the step Δt from differences of t, θ via a quaternion.
    np.testing.assert_allclose(pairs.x, live.extra["x"], rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(pairs.u_m, live.extra["u_m"], rtol=0, atol=1e-15)
    assert np.abs(live.extra["x"][:, 3:9]).max() > 1e-3  # rate and integral states are exercised
    np.testing.assert_array_equal(np.unique(pairs.group), np.arange(ref.duration // SEGMENT_S + 1))


def test_train_from_recordings_only(tmp_path: Path, capsys) -> None:
    rec = tmp_path / "r.csv"
    ref = circle_reference(laps=1.0)
    start = ref.pose[0] + np.array([0.05, 0.05, -0.1])
    write_recording(rec, from_run(simulate(PidTv(), KinematicPlant(), ref, initial_pose=start)))
    toml = tmp_path / "c.toml"
    toml.write_text("[train]\nepochs = 50\nrecorded_epochs = 3\n")  # recordings: the latter
    out = tmp_path / "model"
    assert main(["train", "--from", str(rec), "--config", str(toml), "--out", str(out),
                 "--quiet"]) == 0  # fmt: skip
    info = json.loads((out / "model.json").read_text())
    assert info["training"]["epochs_run"] <= 3
    dataset = info["dataset"]
    assert dataset["samples_per_round"] == [ref.n_samples]  # the recording alone, no DAgger
    assert dataset["source"] == "recordings"
    bad = tmp_path / "short.csv"
    bad.write_text(rec.read_text().splitlines()[0] + "\n")
    assert (
        main(["train", "--from", str(rec), "--from", str(bad), "--out", str(tmp_path / "x")]) == 2
    )
    assert "column t_s: too short" in capsys.readouterr().err and not (tmp_path / "x").exists()


def test_every_message_type_round_trips_through_rosbags(run: Run, tmp_path: Path) -> None:
    """rosbags' own reader, topic by topic, /tf included (read_recording does not read /tf)."""
    rec = from_run(run)
    write_recording(tmp_path / "r.mcap", rec, twist=twist_of(run))
    by_topic: dict[str, list] = {}
    with AnyReader([tmp_path / "r.mcap"], default_typestore=rosbag.TYPESTORE) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        for c, ns, data in reader.messages():
            by_topic.setdefault(c.topic, []).append((ns, reader.deserialize(data, c.msgtype)))
    assert types == {getattr(Topics(), key): kind for key, kind in rosbag.TYPES.items()}
    ns = np.round(rec.t * 1e9).astype(np.int64)
    tf = [m for _, m in by_topic["/tf"]]
    np.testing.assert_array_equal([n for n, _ in by_topic["/tf"]], ns)
    assert {(m.transforms[0].header.frame_id, m.transforms[0].child_frame_id) for m in tf} == {
        ("odom", "base_link")
    }
    np.testing.assert_array_equal([m.transforms[0].transform.translation.x for m in tf],
                                  rec.pose[:, 0])  # fmt: skip
    np.testing.assert_array_equal([m.transforms[0].transform.translation.y for m in tf],
                                  rec.pose[:, 1])  # fmt: skip
    theta = [rosbag._yaw(m.transforms[0].transform.rotation) for m in tf]
    np.testing.assert_allclose(wrap_angle(theta - rec.pose[:, 2]), 0, atol=1e-12)
    cmd = [m for _, m in by_topic["/cmd_vel"]]
    np.testing.assert_array_equal([c.linear.x for c in cmd], rec.v)
    np.testing.assert_array_equal([c.angular.z for c in cmd], rec.omega)
    (plan,) = [m for _, m in by_topic["/plan"]]
    np.testing.assert_array_equal([p.pose.position.x for p in plan.poses], rec.pose_d[:, 0])
    odom = [m for _, m in by_topic["/odom"]]
    np.testing.assert_array_equal([o.twist.twist.linear.x for o in odom], twist_of(run)[:, 0])


def test_a_path_is_read_from_a_bag_plan_or_odom(run: Run, tmp_path: Path) -> None:
    rec = from_run(run)
    write_recording(tmp_path / "r.mcap", rec)
    plan = read_path(tmp_path / "r.mcap")  # default: /plan, timed by its poses' stamps
    np.testing.assert_array_equal(plan.points, rec.pose_d[:, :2])
    np.testing.assert_allclose(plan.times, rec.t - rec.t[0], rtol=0, atol=NS)
    odom = read_path(tmp_path / "r.mcap", "/odom")
    np.testing.assert_array_equal(odom.points, rec.pose[:, :2])
    np.testing.assert_allclose(odom.times, rec.t - rec.t[0], rtol=0, atol=NS)
    desired = read_path(tmp_path / "r.mcap", "/desired_pose")
    np.testing.assert_array_equal(desired.points, rec.pose_d[:, :2])


def test_a_planners_untimed_plan_is_an_untimed_path(tmp_path: Path) -> None:
    """Nav2's planners stamp every pose of a plan alike: its points are the path, no timing."""
    xy = [(0.0, 0.0), (1.0, 0.0), (1.5, 0.5), (2.0, 1.5), (2.0, 2.5)]
    T = rosbag.T
    poses = [T[rosbag.POSE_STAMPED](rosbag._header(0, "map"), rosbag._pose(x, y, 0.0))
             for x, y in xy]  # fmt: skip
    write_raw(tmp_path / "b", {"plan": [(0, T[rosbag.PATH](rosbag._header(0, "map"), poses))]})
    read = read_path(tmp_path / "b")
    np.testing.assert_array_equal(read.points, xy)
    assert read.times is None


@pytest.mark.parametrize(
    ("topic", "match"),
    [
        ("/cmd_vel", "topic /cmd_vel: type geometry_msgs/msg/Twist, expected nav_msgs/msg/Path"),
        ("/nope", "topic /nope: missing \\(the file has /cmd_vel, /desired_pose"),
    ],
)
def test_a_bad_path_topic_is_one_line_exit_2(run: Run, tmp_path: Path, capsys, topic, match):
    write_recording(tmp_path / "r.mcap", from_run(run))
    args = ["track", "--points", str(tmp_path / "r.mcap"), "--path-topic", topic,
            "--controller", "pid_tv", "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and re.match(f"error: {re.escape(str(tmp_path))}.*{match}", err)
    assert not (tmp_path / "out").exists()


def test_track_follows_a_recorded_odom_at_its_recorded_pace(tmp_path: Path) -> None:
    """--points run.mcap --path-topic /odom: the path the robot drove, at the pace it drove it,
    stops included (a dense recording: thinned and approximated, not refused)."""
    n = 600
    t = np.arange(n) * 0.05
    s = np.minimum(0.15 * t, 1.5) + np.maximum(0.15 * (t - 15), 0)  # a 5 s stop at 1.5 m
    s[(t >= 10) & (t < 15)] = 1.5
    xy = np.column_stack([s, 0.3 * np.sin(s)])
    rows = "".join(f"{a!r},{x!r},{y!r}\n" for a, (x, y) in zip(t.tolist(), xy.tolist(),
                                                                 strict=True))  # fmt: skip
    (tmp_path / "odom.csv").write_text("t,pose.pose.position.x,pose.pose.position.y\n" + rows)
    out = tmp_path / "out"
    args = ["track", "--points", str(tmp_path / "odom.csv"), "--controller", "pid_tv",
            "--out", str(out), "--quiet", "--record", str(tmp_path / "rec.mcap")]  # fmt: skip
    assert main(args) == 0
    back = read_recording(tmp_path / "rec.mcap")
    lap = back.t <= t[-1] + 0.1  # the first pass
    assert abs(back.t[lap][-1] - t[-1]) < 0.1
    standing = (back.t > 10.5) & (back.t < 14.5)
    np.testing.assert_allclose(back.v_d[standing], 0, atol=1e-9)
    moving = (back.t > 1) & (back.t < 9)
    np.testing.assert_allclose(np.hypot(*np.diff(back.pose_d[moving, :2], axis=0).T) / 0.1,
                               0.15 * np.sqrt(1 + (0.3 * np.cos(back.pose_d[moving, 0][1:]))**2),
                               rtol=0.05)  # fmt: skip


def test_track_follows_the_odom_of_a_bag(run: Run, tmp_path: Path, capsys) -> None:
    write_recording(tmp_path / "r.mcap", from_run(run))
    args = ["track", "--points", str(tmp_path / "r.mcap"), "--path-topic", "/odom",
            "--controller", "pid_tv", "--out", str(tmp_path / "out")]  # fmt: skip
    assert main(args) == 0
    out = capsys.readouterr().out  # 4.2 s of /odom, 43 samples, are 42 periods of Δt = 0.1 s
    assert "path: 43 samples per lap" in out and "4.2 s" in out


def test_bench_records_the_first_run_of_its_results(tmp_path: Path, capsys) -> None:
    out, record = tmp_path / "out", tmp_path / "first.mcap"
    args = ["bench", "--out", str(out), "--runs", "2", "--paths", "circle", "--disturbances",
            "offset,nominal", "--controllers", "kanayama,pid_tv", "--no-throughput",
            "--record", str(record)]  # fmt: skip
    assert main(args) == 0
    assert f"wrote {record} (the run circle/offset kanayama seed 0" in capsys.readouterr().out
    with (out / "results.csv").open() as f:
        first = next(csv.DictReader(f))
    rec = read_recording(record)
    delta = np.hypot(*(rec.pose_d[:, :2] - rec.pose[:, :2]).T)
    assert float(first["max_position_error_m"]) == pytest.approx(delta.max(), rel=1e-9)  # 10 digits
    assert delta[0] > 0.05  # the offset start: the disturbance was recorded too
