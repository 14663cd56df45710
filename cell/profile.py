"""A robot profile: which arm, which tool point, where it starts, how its servos and joints are
limited. One frozen dataclass, light to import (the CLI builds its options from it), used by the
cell (:class:`cell.cellrun.RunSettings` ``robot``) and by ``solecell robot``.

Frames: ``tcp_offset_mm`` / ``tcp_rpy_deg`` are given in the tool link's frame (a nozzle on a bare
flange: the tip's position and the nozzle axis' turn from the flange frame); ``home_rad`` are
joint values of the chain from the base to the tool link, base first. Where the base stands is
the station's business (:class:`cell.station.CellLayout`).
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass

from .checks import check_array, check_number
from .errors import InputError

__all__ = ["RobotProfile", "DEFAULT_JOINT_ACCELERATION_RAD_S2", "urdf_chain", "urdf_tree",
           "urdf_joint_origins", "movable_chain", "MOVABLE"]

MOVABLE = ("revolute", "continuous", "prismatic")
"""URDF joint types that move (the others: fixed, and floating or planar, which a serial arm's
chain does not have)."""

DEFAULT_JOINT_ACCELERATION_RAD_S2 = 10.0
"""The acceleration limit of every joint of an arm whose profile gives none, in [rad/s^2].

A conservative assumption, the same for every arm (so a copy of a URDF behaves as the original):
URDFs carry no acceleration limits, and for the built-in Indy7 Neuromeka publishes none either
(its ``indy7_v3/joint_limits.yaml`` in github.com/neuromeka-robotics/indy-ros2 switches them off;
the older ``indy7_v2`` file's 3 rad/s^2 stands beside placeholder efforts of 10-60 N m, not the
real 80-432). Franka publishes 7.5-20 rad/s^2 for the Panda's joints (frankaemika.github.io,
"Robot and interface specifications"); 10 rad/s^2 is below what cobots of the Indy7's class
reach. Give the arm's own numbers in ``joint_acceleration_limit_rad_s2`` when they are known.
"""


@dataclass(frozen=True)
class RobotProfile:
    """Which arm the cell uses and how it is driven.

    The defaults are the built-in arm, Neuromeka's Indy7 with SoleCell's dispensing valve
    (``urdf/indy7.urdf``, whose link ``tcp`` is the nozzle tip), driven as the cell's servo
    model drives every arm.

    Attributes:
        urdf: the arm's URDF file; None = the built-in arm (:data:`cell.arm.DEFAULT_URDF`).
        tool_link: the URDF link the tool is mounted on (its frame, moved by the TCP offset,
            is the TCP).
        tcp_offset_mm: (3,) the nozzle tip in the tool link's frame, mm.
        tcp_rpy_deg: (3,) roll, pitch, yaw of the TCP frame in the tool link's frame, degrees,
            URDF convention (about the fixed x, then y, then z axes); the TCP's z axis is the
            nozzle axis, pointing out of the nozzle.
        home_rad: (dof,) the start configuration (the seed of the first IK sample); None =
            found by a multi-start search along the path (:func:`cell.startpose.find_start`).
        position_gain_1_s: servo position loop gain in [1/s] (industrial servos: 30-150 /s).
        velocity_gain: servo velocity gain (PyBullet's ``velocityGain``, 0..1; 1 tracks the
            target velocity fully). 0.6 measured on the built-in arm's default cycle: tracking
            error 0.043 mm max and TCP speed 1.4 % off the plan at most, against 0.084 mm and
            3.3 % (a start transient) with 0.3. An arm with a light wrist needs 1.0 (xarm6:
            below it, its wrist joint shakes at up to 90 rad/s off its command).
        joint_acceleration_limit_rad_s2: (dof,) per-joint acceleration limits in [rad/s^2]
            (URDFs carry none); None = :data:`DEFAULT_JOINT_ACCELERATION_RAD_S2` for every
            joint (:meth:`acceleration_limits_rad_s2`).
    """

    urdf: str | None = None
    tool_link: str = "tcp"
    tcp_offset_mm: tuple[float, float, float] = (0.0, 0.0, 0.0)
    tcp_rpy_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    home_rad: tuple[float, ...] | None = None
    position_gain_1_s: float = 100.0
    velocity_gain: float = 0.6
    joint_acceleration_limit_rad_s2: tuple[float, ...] | None = None

    def __post_init__(self):
        put = object.__setattr__
        if self.urdf is not None:
            if not isinstance(self.urdf, (str, os.PathLike)) or not os.fspath(self.urdf):
                raise InputError(f"robot.urdf must be a file path or none, got {self.urdf!r}")
            if not os.path.isfile(self.urdf):
                raise InputError(f"robot.urdf {self.urdf}: no such file")
            put(self, "urdf", os.fspath(self.urdf))
        if not isinstance(self.tool_link, str) or not self.tool_link:
            raise InputError(f"robot.tool_link must be a link name, got {self.tool_link!r}")
        for name in ("tcp_offset_mm", "tcp_rpy_deg"):
            put(self, name, tuple(check_array(getattr(self, name), f"robot.{name}", (3,)).tolist()))
        if max(abs(v) for v in self.tcp_offset_mm) > 2000.0:
            raise InputError(f"robot.tcp_offset_mm {self.tcp_offset_mm} is over 2 m: in mm?")
        for name in ("home_rad", "joint_acceleration_limit_rad_s2"):
            if getattr(self, name) is not None:
                put(self, name, tuple(check_array(getattr(self, name), f"robot.{name}",
                                                  (None,), min_rows=1).tolist()))
        if self.joint_acceleration_limit_rad_s2 is not None and min(
                self.joint_acceleration_limit_rad_s2) <= 0:
            raise InputError("robot.joint_acceleration_limit_rad_s2 must all be > 0")
        check_number(self.position_gain_1_s, "robot.position_gain_1_s", positive=True, high=1000.0)
        check_number(self.velocity_gain, "robot.velocity_gain", low=0.0, high=1.0)
        # the tool link and the joint counts against the URDF itself, before any stage runs
        joints = urdf_chain(self.urdf, self.tool_link)
        for name in ("home_rad", "joint_acceleration_limit_rad_s2"):
            values = getattr(self, name)
            if values is not None and len(values) != len(joints):
                raise InputError(f"robot.{name} has {len(values)} values; the arm has "
                                 f"{len(joints)} joints from its base to {self.tool_link!r} "
                                 f"({', '.join(joints)})")

    def acceleration_limits_rad_s2(self, dof: int) -> tuple[float, ...]:
        """(dof,) joint acceleration limits in [rad/s^2]: the profile's, or the default.

        Raises:
            InputError: the profile gives a number of limits other than ``dof``.
        """
        limits = self.joint_acceleration_limit_rad_s2
        if limits is None:
            return (DEFAULT_JOINT_ACCELERATION_RAD_S2,) * dof
        if len(limits) != dof:
            raise InputError(f"robot.joint_acceleration_limit_rad_s2 has {len(limits)} values; "
                             f"the arm has {dof} joints")
        return limits


def urdf_chain(urdf: str | None, tool_link: str) -> tuple[str, ...]:
    """The movable joints of a URDF from its root to ``tool_link``, base first (the joint order
    of :func:`cell.arm.load_arm`), read from its XML (none: the built-in Indy7).

    Raises:
        InputError: not a URDF's XML, or no link ``tool_link`` (the message lists its links).
    """
    if urdf is None:
        from .resources import urdf_path

        urdf = os.fspath(urdf_path("indy7.urdf"))  # cell.arm.DEFAULT_URDF
    links, parent = urdf_tree(urdf)
    if tool_link not in links:
        raise InputError(f"robot.tool_link {tool_link!r}: no such link in {os.path.basename(urdf)}; "
                         f"its links are: {', '.join(links)}")
    return movable_chain(parent, tool_link)


def urdf_tree(urdf: str | os.PathLike) -> tuple[tuple[str, ...], dict[str, tuple[str, str, str]]]:
    """A URDF's link names and ``{child link: (joint name, joint type, parent link)}``, from its
    XML (read once per file version).

    Raises:
        InputError: not a URDF's XML.
    """
    return _tree(*_version(urdf))[:2]


def urdf_joint_origins(urdf: str | os.PathLike) -> dict[str, tuple[tuple[float, ...], ...]]:
    """``{joint name: (origin xyz (3,) m, origin rpy (3,) rad, unit axis (3,))}`` of a URDF's
    joints, from its XML (the URDF's defaults where absent: zeros, and the axis (1, 0, 0)).

    Raises:
        InputError: not a URDF's XML.
    """
    return _tree(*_version(urdf))[2]


def _version(urdf: str | os.PathLike) -> tuple[str, int, int]:
    path = os.path.abspath(urdf)
    st = os.stat(path)
    return path, st.st_mtime_ns, st.st_size


def movable_chain(parent: dict[str, tuple[str, str, str]], tool_link: str) -> tuple[str, ...]:
    """The movable joints from the root to ``tool_link`` of a :func:`urdf_tree`, base first."""
    names: list[str] = []
    link, seen = tool_link, set()
    while link in parent and link not in seen:
        seen.add(link)
        name, kind, link = parent[link]
        if kind in MOVABLE:
            names.append(name)
    return tuple(reversed(names))


@functools.lru_cache(maxsize=64)
def _tree(path: str, mtime_ns: int, size: int):
    # xml.etree (the standard library), not yourdfpy: settings stay cheap to check (~1 ms)
    import xml.etree.ElementTree as ET

    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, OSError) as exc:
        raise InputError(f"robot.urdf {path}: not a URDF ({exc})") from None
    links = tuple(str(e.get("name")) for e in root.iter("link"))
    if root.tag != "robot" or not links:
        raise InputError(f"robot.urdf {path}: not a URDF (no <robot> with links)")
    parent: dict[str, tuple[str, str, str]] = {}
    origins: dict[str, tuple[tuple[float, ...], ...]] = {}

    def floats(e, attr: str, default: str) -> tuple[float, ...]:
        text = default if e is None else e.get(attr, default)
        try:
            values = tuple(float(v) for v in text.split())
        except ValueError:
            values = ()
        if len(values) != 3:
            raise InputError(f"robot.urdf {path}: joint {j.get('name')!r}: {attr}={text!r} is "
                             "not three numbers")
        return values

    for j in root.findall("joint"):  # not the <joint> of a <transmission>
        child, par = j.find("child"), j.find("parent")
        if child is not None and par is not None:
            parent[str(child.get("link"))] = (str(j.get("name")), str(j.get("type")),
                                              str(par.get("link")))
        origin = j.find("origin")
        axis = floats(j.find("axis"), "xyz", "1 0 0")
        norm = math.hypot(*axis) or 1.0
        origins[str(j.get("name"))] = (floats(origin, "xyz", "0 0 0"), floats(origin, "rpy", "0 0 0"),
                                       tuple(a / norm for a in axis))
    return links, parent, origins
