"""The controller export: joints.csv with the URDF's joint names and the glue command, its side
JSON, and a ROS 2 bag read back with rosbags."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cell.dispenser import Dispenser, GlueConfig
from cell.errors import InputError, OutputError, OutputExistsError
from cell.export import (
    ROS_TOPICS,
    controller_info,
    flow_command,
    joint_columns,
    robot_name,
    side_path,
    write_joints_csv,
    write_ros2_bag,
)
from cell.ik import JointTrajectory
from cell.io import read_csv
from cell.resources import urdf_path

NAMES = ("shoulder_pan", "shoulder_lift", "elbow", "wrist_1", "wrist_2", "wrist_3")


def trajectory(n=501, rate=1000.0):
    """A joint trajectory with exact velocities and accelerations (sines), and a TCP circle."""
    t = np.arange(n) / rate
    w = np.arange(1, 7) * 2.0
    q = 0.1 * np.sin(np.outer(t, w))
    tcp = np.column_stack([800 + 50 * np.cos(t), 50 * np.sin(t), np.full(n, 30.0)])
    rot = np.broadcast_to(np.diag([1.0, -1.0, -1.0]), (n, 3, 3)).copy()
    return JointTrajectory(t, q, NAMES, tcp, rot, np.zeros(n), np.zeros(n), np.full(6, 3.0),
                           qd_rad_s=0.1 * w * np.cos(np.outer(t, w)),
                           qdd_rad_s2=-0.1 * w**2 * np.sin(np.outer(t, w)),
                           acceleration_limit=np.full(6, 10.0))


def info(jt):
    return controller_info(jt, robot="arm", urdf="/somewhere/arm.urdf", tool_link="tcp",
                           tcp_offset_mm=(0, 0, 12.5), base_position_mm=(620, -450, 0),
                           base_orientation_xyzw=(0, 0, 0.7071068, 0.7071068), flow=True)


def test_joints_csv_names_joints_units_and_glue(tmp_path):
    jt = trajectory()
    flow = np.linspace(0.0, 150.0, len(jt.t_s))
    path = write_joints_csv(tmp_path / "joints.csv", jt, flow_mm3_s=flow, info=info(jt))
    cols = read_csv(path)
    assert list(cols) == joint_columns(NAMES, flow=True)
    assert list(cols)[:2] == ["t_s", "shoulder_pan_rad"] and list(cols)[-1] == "flow_mm3_s"
    assert "elbow_rad_s" in cols and "wrist_3_rad_s2" in cols
    np.testing.assert_allclose(cols["elbow_rad"], jt.q_rad[:, 2], atol=1e-9)
    np.testing.assert_allclose(cols["elbow_rad_s"], jt.qd_rad_s[:, 2], atol=1e-9)
    np.testing.assert_allclose(cols["wrist_3_rad_s2"], jt.qdd_rad_s2[:, 5], atol=1e-8)
    np.testing.assert_allclose(cols["flow_mm3_s"], flow, atol=1e-9)
    side = json.loads(side_path(path).read_text())
    assert side["robot"] == "arm" and side["urdf"] == "arm.urdf" and side["tool_link"] == "tcp"
    assert side["tcp_offset_mm"] == [0, 0, 12.5] and side["frame"] == "world"
    assert side["base_position_mm"] == [620, -450, 0] and side["joint_names"] == list(NAMES)
    assert side["columns"] == list(cols) and side["rate_hz"] == pytest.approx(1000.0)
    assert side["acceleration_limit_rad_s2"] == [10.0] * 6
    with pytest.raises(OutputExistsError):  # neither file is replaced without force
        write_joints_csv(path, jt, flow_mm3_s=flow, info=info(jt))
    (tmp_path / "j2.json").write_text("mine")
    with pytest.raises(OutputExistsError):
        write_joints_csv(tmp_path / "j2.csv", jt, info=info(jt))
    assert not (tmp_path / "j2.csv").exists() and (tmp_path / "j2.json").read_text() == "mine"


@pytest.mark.parametrize("mode", ["constant", "speed-synchronised"])
def test_flow_command_is_the_dispensers_rule(world, mode):
    glue = GlueConfig(flow_mode=mode, flow_mm3_s=150.0, nominal_speed_mm_s=100.0,
                      max_flow_factor=3.0)
    body = world.add_box((10.0, 10.0, 10.0), (0.0, 0.0, 0.0))
    dispenser = Dispenser(world, glue, target_bodies=[body], rng=np.random.default_rng(0))
    speed = np.array([0.0, 20.0, 100.0, 250.0, 400.0])
    np.testing.assert_allclose(flow_command(glue, speed),
                               [dispenser.flow_mm3_s(v) for v in speed], rtol=1e-12)
    if mode == "speed-synchronised":
        np.testing.assert_allclose(flow_command(glue, speed), [0, 30, 150, 375, 450])


def test_robot_name_is_the_urdfs():
    assert robot_name(urdf_path("indy7.urdf")) == "solecell_indy7"
    with pytest.raises(InputError, match="cannot read the URDF"):
        robot_name("/no/such.urdf")


def test_ros2_bag_reads_back_with_rosbags(tmp_path):
    rosbags = pytest.importorskip("rosbags")  # noqa: F841
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_typestore

    jt = trajectory()
    flow = np.linspace(10.0, 150.0, len(jt.t_s))
    out = write_ros2_bag(tmp_path / "bag", jt, flow_mm3_s=flow, info=info(jt))
    store = get_typestore(Stores.ROS2_HUMBLE)
    got: dict = {}
    with Reader(out) as reader:
        assert {c.topic: c.msgtype for c in reader.connections} == ROS_TOPICS
        for conn, stamp, raw in reader.messages():
            got.setdefault(conn.topic, []).append((stamp, store.deserialize_cdr(raw, conn.msgtype)))
    (_, traj), = got["/joint_trajectory"]
    assert tuple(traj.joint_names) == NAMES and len(traj.points) == len(jt.t_s)
    assert traj.header.frame_id == "world"
    k = 321
    p = traj.points[k]
    np.testing.assert_allclose(p.positions, jt.q_rad[k], atol=1e-12)
    np.testing.assert_allclose(p.velocities, jt.qd_rad_s[k], atol=1e-12)
    np.testing.assert_allclose(p.accelerations, jt.qdd_rad_s2[k], atol=1e-12)
    assert p.time_from_start.sec + 1e-9 * p.time_from_start.nanosec == pytest.approx(jt.t_s[k])
    (_, tcp_path), = got["/tcp_path"]
    assert len(tcp_path.poses) == len(jt.t_s) and tcp_path.header.frame_id == "world"
    pose = tcp_path.poses[k].pose
    np.testing.assert_allclose([pose.position.x, pose.position.y, pose.position.z],
                               jt.tcp_mm[k] / 1000.0, atol=1e-12)  # metres in ROS
    q = pose.orientation
    np.testing.assert_allclose(np.abs([q.x, q.y, q.z, q.w]), [1, 0, 0, 0], atol=1e-12)
    flows = got["/glue/flow_mm3_s"]
    assert len(flows) == len(jt.t_s) and flows[k][0] == round(jt.t_s[k] * 1e9)
    assert flows[k][1].data == pytest.approx(flow[k])
    (_, meta), = got["/solecell/controller"]
    assert json.loads(meta.data)["tool_link"] == "tcp"
    with pytest.raises(OutputExistsError):
        write_ros2_bag(out, jt)
    write_ros2_bag(out, jt, force=True)  # replaced whole: no flow topic now
    with Reader(out) as reader:
        assert "/glue/flow_mm3_s" not in {c.topic for c in reader.connections}
    assert [p.name for p in tmp_path.iterdir()] == ["bag"]  # no partial folder left
    (tmp_path / "file").write_text("x")
    with pytest.raises(OutputError, match="not a ROS 2 bag"):
        write_ros2_bag(tmp_path / "file", jt, force=True)
