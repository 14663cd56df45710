"""What a robot controller loads: the joint trajectory with the glue command, as CSV or ROS 2 bag.

- ``joints.csv``: ``t_s``, then per joint (the URDF's names, base to tool) ``<name>_rad``, then
  ``<name>_rad_s``, then ``<name>_rad_s2``, then ``flow_mm3_s`` (the glue flow command at that
  sample) when given; one row per controller sample.
- ``joints.json`` beside it (:func:`controller_info`): the robot, its URDF, the tool link and
  TCP offset, the base pose in the world frame, the rate, the limits it was timed for, the
  columns and their units.
- a ROS 2 bag (:func:`write_ros2_bag`, needs the optional ``rosbags``: ``pip install
  solecell[ros]``): one ``trajectory_msgs/msg/JointTrajectory`` on ``/joint_trajectory``, the
  TCP path as one ``nav_msgs/msg/Path`` on ``/tcp_path`` (frame ``world``), the glue command as
  ``std_msgs/msg/Float64`` on ``/glue/flow_mm3_s`` at each sample's time, and
  :func:`controller_info` as JSON in a ``std_msgs/msg/String`` on ``/solecell/controller``.
  ROS messages are SI (REP 103): the TCP path is in metres there, times from 0.
"""

from __future__ import annotations

import json
import logging
import os
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .checks import check_array
from .errors import CellError, InputError, OutputError, OutputExistsError
from .io import check_writable, json_default, write_csv, write_json

if TYPE_CHECKING:
    from .dispenser import GlueConfig
    from .ik import JointTrajectory

__all__ = ["EXPORT_FORMATS", "joint_columns", "flow_command", "robot_name", "controller_info",
           "write_joints_csv", "write_ros2_bag", "side_path", "ROS_TOPICS"]

logger = logging.getLogger(__name__)

EXPORT_FORMATS = ("csv", "ros2bag")

ROS_TOPICS = {"/joint_trajectory": "trajectory_msgs/msg/JointTrajectory",
              "/tcp_path": "nav_msgs/msg/Path",
              "/glue/flow_mm3_s": "std_msgs/msg/Float64",
              "/solecell/controller": "std_msgs/msg/String"}
"""The topics of an exported bag and their message types."""

_M_PER_MM = 1e-3  # ROS messages are in metres (REP 103); the library is in mm


def joint_columns(joint_names: Sequence[str], *, flow: bool = False) -> list[str]:
    """``t_s``, ``<name>_rad`` per joint, ``<name>_rad_s`` per joint, ``<name>_rad_s2`` per
    joint, and ``flow_mm3_s`` with ``flow``."""
    names = list(joint_names)
    return (["t_s"] + [f"{n}_rad" for n in names] + [f"{n}_rad_s" for n in names]
            + [f"{n}_rad_s2" for n in names] + (["flow_mm3_s"] if flow else []))


def flow_command(glue: GlueConfig, tcp_speed_mm_s) -> np.ndarray:
    """(N,) glue flow command [mm^3/s] at planned TCP speeds (N,) [mm/s], following the flow
    mode: the rule of :meth:`cell.dispenser.Dispenser.flow_mm3_s`, vectorised (a test holds
    the two equal)."""
    speed = check_array(tcp_speed_mm_s, "tcp_speed_mm_s", (None,))
    if glue.flow_mode == "constant":
        return np.full(len(speed), float(glue.flow_mm3_s))
    return glue.flow_mm3_s * np.minimum(speed / glue.nominal_speed_mm_s, glue.max_flow_factor)


def robot_name(urdf: str | os.PathLike) -> str:
    """The ``<robot name="...">`` of a URDF file (its file name if it has none)."""
    import xml.etree.ElementTree as ET

    try:
        name = ET.parse(urdf).getroot().get("name")
    except (OSError, ET.ParseError) as exc:
        raise InputError(f"{urdf}: cannot read the URDF ({exc})") from None
    return name or Path(urdf).stem


def controller_info(jt: JointTrajectory, *, robot: str, urdf: str | os.PathLike, tool_link: str,
                    tcp_offset_mm=(0.0, 0.0, 0.0), tcp_rpy_deg=(0.0, 0.0, 0.0),
                    base_position_mm=(0.0, 0.0, 0.0),
                    base_orientation_xyzw=(0.0, 0.0, 0.0, 1.0), flow: bool = False,
                    extra: dict | None = None) -> dict:
    """The side information a controller needs with the joint trajectory (``joints.json``).

    Args:
        jt: the joint trajectory.
        robot: the robot's name (the URDF's ``<robot name>``).
        urdf: the URDF file (its name is recorded, not its folder).
        tool_link: the link the TCP offset is given in.
        tcp_offset_mm, tcp_rpy_deg: the TCP (nozzle tip) in the tool link's frame, mm and
            roll-pitch-yaw degrees.
        base_position_mm, base_orientation_xyzw: the robot base in the world frame.
        flow: the CSV has a ``flow_mm3_s`` column.
        extra: more entries (e.g. where the trajectory came from).
    """
    dt = np.diff(jt.t_s)
    info = {
        "robot": robot, "urdf": Path(urdf).name, "tool_link": tool_link,
        "tcp_offset_mm": [float(v) for v in tcp_offset_mm],
        "tcp_rpy_deg": [float(v) for v in tcp_rpy_deg],
        "frame": "world", "frames": {
            "base_pose": "world (the conveyor's fixed frame: belt surface z = 0, +x belt travel)",
            "joints": "joint space (rad), URDF joint order base to tool",
            "tcp_path": "world"},
        "base_position_mm": [float(v) for v in base_position_mm],
        "base_orientation_xyzw": [float(v) for v in base_orientation_xyzw],
        "joint_names": list(jt.joint_names),
        "samples": int(len(jt.t_s)), "duration_s": jt.duration,
        "rate_hz": round(float(1.0 / np.median(dt)), 6) if len(dt) else None,
        "velocity_limit_rad_s": jt.velocity_limit.tolist(),
        "acceleration_limit_rad_s2": (None if jt.acceleration_limit is None
                                      else jt.acceleration_limit.tolist()),
        "retimed": bool(jt.slowed), "slowdown": float(jt.slowdown),
        "columns": joint_columns(jt.joint_names, flow=flow),
        "units": {"t_s": "s", "_rad": "rad", "_rad_s": "rad/s", "_rad_s2": "rad/s^2",
                  "flow_mm3_s": "mm^3/s"},
    }
    info.update(extra or {})
    return info


def side_path(csv_path: str | os.PathLike) -> Path:
    """Where the side JSON of a joints CSV goes: the same name with ``.json``."""
    return Path(csv_path).with_suffix(".json")


def _table(jt: JointTrajectory, flow_mm3_s) -> np.ndarray:
    cols = [jt.t_s[:, None], jt.q_rad, jt.velocities(), jt.accelerations()]
    if flow_mm3_s is not None:
        cols.append(check_array(flow_mm3_s, "flow_mm3_s", (len(jt.t_s),))[:, None])
    return np.hstack(cols) + 0.0  # no "-0" in the file


def write_joints_csv(path: str | os.PathLike, jt: JointTrajectory, *, flow_mm3_s=None,
                     info: dict | None = None, force: bool = False) -> Path:
    """Write the joint trajectory as ``joints.csv`` (:func:`joint_columns`) and, with ``info``
    (:func:`controller_info`), its side JSON (:func:`side_path`).

    Args:
        path: the CSV.
        jt: the joint trajectory (exact velocities and accelerations when it has them, else
            finite differences).
        flow_mm3_s: (N,) the glue flow command per sample, or None for no column.
        info: the side JSON's content, or None for no side file.
        force: replace existing files.
    """
    if info is not None:
        check_writable(side_path(path), force)  # fail before writing either
    out = write_csv(path, joint_columns(jt.joint_names, flow=flow_mm3_s is not None),
                    _table(jt, flow_mm3_s), force=force, fmt="%.10g")
    if info is not None:
        write_json(side_path(path), info, force=force)
    return out


def _rosbags():
    try:
        from rosbags.rosbag2 import Writer
        from rosbags.typesys import Stores, get_typestore
    except ImportError:
        raise InputError("writing a ROS 2 bag needs the rosbags package: "
                         "pip install 'solecell[ros]'") from None
    return Writer, get_typestore(Stores.ROS2_HUMBLE)


def write_ros2_bag(path: str | os.PathLike, jt: JointTrajectory, *, flow_mm3_s=None,
                   info: dict | None = None, force: bool = False) -> Path:
    """Write the joint trajectory, the TCP path, the glue command and the side information as
    a ROS 2 bag folder (sqlite3 storage) at ``path``.

    The bag is written into a hidden sibling and renamed into place once it reads back whole:
    ``path`` holds a complete bag or nothing.

    Raises:
        InputError: rosbags is not installed.
        OutputExistsError: ``path`` exists and ``force`` is false.
        OutputError: ``path`` is a file, or the bag could not be written or read back.
    """
    Writer, store = _rosbags()
    out = Path(path)
    if out.exists() and not force:
        raise OutputExistsError(out)
    if out.exists() and not (out.is_dir() and (out / "metadata.yaml").is_file()):
        raise OutputError(f"{out} exists and is not a ROS 2 bag; refusing to replace it", out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    T = store.types
    flow = None if flow_mm3_s is None else check_array(flow_mm3_s, "flow_mm3_s", (len(jt.t_s),))
    stamps = np.round(jt.t_s * 1e9).astype(np.int64)

    def when(ns: int):
        return int(ns // 1_000_000_000), int(ns % 1_000_000_000)

    header = T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](sec=0, nanosec=0),
                                      frame_id="world")
    qd, qdd = jt.velocities(), jt.accelerations()
    points = [T["trajectory_msgs/msg/JointTrajectoryPoint"](
        positions=jt.q_rad[k].copy(), velocities=qd[k].copy(), accelerations=qdd[k].copy(),
        effort=np.empty(0), time_from_start=T["builtin_interfaces/msg/Duration"](
            *when(int(stamps[k])))) for k in range(len(jt.t_s))]
    traj_msg = T["trajectory_msgs/msg/JointTrajectory"](header=header,
                                                         joint_names=list(jt.joint_names),
                                                         points=points)
    from scipy.spatial.transform import Rotation

    quats = Rotation.from_matrix(jt.tcp_rot).as_quat()  # (x, y, z, w), as geometry_msgs
    poses = [T["geometry_msgs/msg/PoseStamped"](
        header=T["std_msgs/msg/Header"](stamp=T["builtin_interfaces/msg/Time"](
            *when(int(stamps[k]))), frame_id="world"),
        pose=T["geometry_msgs/msg/Pose"](
            position=T["geometry_msgs/msg/Point"](*(jt.tcp_mm[k] * _M_PER_MM).tolist()),
            orientation=T["geometry_msgs/msg/Quaternion"](*quats[k].tolist())))
        for k in range(len(jt.t_s))]
    path_msg = T["nav_msgs/msg/Path"](header=header, poses=poses)
    info_msg = T["std_msgs/msg/String"](data=json.dumps(info or {}, default=json_default))
    try:
        with Writer(tmp, version=9) as bag:
            conns = {topic: bag.add_connection(topic, kind, typestore=store)
                     for topic, kind in ROS_TOPICS.items()
                     if flow is not None or topic != "/glue/flow_mm3_s"}
            for topic, msg in (("/solecell/controller", info_msg), ("/joint_trajectory", traj_msg),
                               ("/tcp_path", path_msg)):
                bag.write(conns[topic], 0, store.serialize_cdr(msg, ROS_TOPICS[topic]))
            if flow is not None:
                kind = ROS_TOPICS["/glue/flow_mm3_s"]
                for k in range(len(flow)):
                    bag.write(conns["/glue/flow_mm3_s"], int(stamps[k]),
                              store.serialize_cdr(T[kind](data=float(flow[k])), kind))
        _verify_bag(tmp, len(jt.t_s), flow is not None)
        if out.exists():
            if not force:
                raise OutputExistsError(out)
            shutil.rmtree(out)
        tmp.rename(out)
    except (CellError, OutputExistsError):
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    except Exception as exc:  # rosbags and the OS raise many kinds
        shutil.rmtree(tmp, ignore_errors=True)
        raise OutputError(f"cannot write the ROS 2 bag {out}: {exc}", out) from None
    logger.info("wrote %s (%d samples)", out, len(jt.t_s))
    return out


def _verify_bag(bag: Path, samples: int, flow: bool) -> None:
    """The bag reads back with one trajectory of ``samples`` points (a write is done when it is
    verified)."""
    from rosbags.rosbag2 import Reader

    _, store = _rosbags()
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        for conn, _, raw in reader.messages([c for c in reader.connections
                                             if c.topic == "/joint_trajectory"]):
            n = len(store.deserialize_cdr(raw, conn.msgtype).points)
            if n != samples:
                raise OutputError(f"{bag}: the trajectory read back has {n} of {samples} points")
    want = {"/joint_trajectory": 1, "/tcp_path": 1, "/solecell/controller": 1}
    if flow:
        want["/glue/flow_mm3_s"] = samples
    if counts != want:
        raise OutputError(f"{bag}: read back {counts}, expected {want}")
