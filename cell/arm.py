"""The arm: a serial URDF arm loaded in a :class:`cell.world.World`, its FK and reach.

The arm is any serial 6- or 7-axis URDF (the built-in Neuromeka Indy7, ``urdf/indy7.urdf``, by
default) with a named tool link; the TCP is a fixed frame in the tool link's frame (the tool
link itself by default, or a nozzle tip given by an offset and a turn from a bare flange).
Positions are in the *world frame* (the conveyor's: belt surface z = 0, +x belt travel, origin
on the scanner's laser plane), in mm; the robot base frame is only where the URDF is placed.
Joint values are PyBullet's: rad (m for a prismatic joint, which the project's arms do not
have). Everything PyBullet goes through the world's methods; :func:`fk_yourdfpy` checks them
against an independent model of the same URDF. Nothing depends on the URDF file's path: a copy
behaves as the original.
"""

from __future__ import annotations

import functools
import logging
import os
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .checks import check_array, check_points, check_unit_quaternion
from .errors import CellWarning, InputError, ReachError, RobotModelError
from .resources import urdf_path
from .world import World, to_m, to_mm

__all__ = ["DEFAULT_URDF", "Arm", "load_arm", "tcp_frame", "fk", "fk_yourdfpy", "check_reach"]

logger = logging.getLogger(__name__)

DEFAULT_URDF = urdf_path("indy7.urdf")
"""The built-in arm: Neuromeka's Indy7 with SoleCell's dispensing valve (TCP link ``tcp``)."""


@dataclass(frozen=True)
class Arm:
    """A serial arm loaded in a :class:`World`, with the data IK and execution need.

    Attributes:
        world: the world the arm lives in.
        body: PyBullet body id.
        urdf: the URDF file.
        tool_link: name of the TCP link; ``tool_index`` its PyBullet link index.
        joint_indices: (dof,) PyBullet indices of the joints from base to tool, in order.
        joint_names: (dof,) their URDF names.
        lower_rad, upper_rad: (dof,) joint position limits (+-inf for continuous joints).
        velocity_limit: (dof,) joint velocity limits in [rad/s].
        effort_limit: (dof,) joint effort limits in [N m].
        home_rad: (dof,) the seed of the first IK sample when no q0 is given; None = found by a
            search along the path (:func:`cell.startpose.find_start`).
        tcp_offset_mm: (3,) the TCP's origin in the tool link's frame, mm.
        tcp_rotation: (3, 3) the TCP's axes in the tool link's frame.
        base_position_mm, base_orientation_xyzw: where the base link frame is, world frame.
        shoulder_mm: (3,) centre of the reach sphere (on the first joint's axis), world frame.
        reach_mm: radius of a sphere about ``shoulder_mm`` outside which the TCP never gets
            (sum of the fixed distances along the chain: a guaranteed upper bound, not tight).
        mount: the body the base stands on (the station's stand), None for an arm loaded alone.
    """

    world: World
    body: int
    urdf: Path
    tool_link: str
    tool_index: int
    joint_indices: tuple[int, ...]
    joint_names: tuple[str, ...]
    lower_rad: np.ndarray
    upper_rad: np.ndarray
    velocity_limit: np.ndarray
    effort_limit: np.ndarray
    home_rad: np.ndarray | None
    tcp_offset_mm: np.ndarray
    tcp_rotation: np.ndarray
    base_position_mm: np.ndarray
    base_orientation_xyzw: np.ndarray
    shoulder_mm: np.ndarray
    reach_mm: float
    mount: int | None = None

    @property
    def dof(self) -> int:
        """Number of arm joints (6 or 7 typically)."""
        return len(self.joint_indices)

    @property
    def client(self) -> int:
        """The PyBullet client id of the arm's world."""
        return self.world.client

    def set_joints(self, q_rad) -> None:
        """Teleport the arm to joint positions ``q_rad`` (dof,) with zero velocity."""
        self.world.set_joint_positions(self.body, self.joint_indices, q_rad)

    def joints(self) -> np.ndarray:
        """Current joint positions (dof,) in rad."""
        return self.world.joint_positions(self.body, self.joint_indices)

    def tcp(self) -> tuple[np.ndarray, np.ndarray]:
        """Current TCP pose: ((3,) position in mm, (3, 3) rotation), world frame."""
        p, r = self.world.link_poses(self.body, [self.tool_index])
        return p[0] + r[0] @ self.tcp_offset_mm, r[0] @ self.tcp_rotation

    @property
    def reference_rad(self) -> np.ndarray:
        """(dof,) the URDF's zero pose clipped into the joint limits (where a loaded arm stands
        when it has no home)."""
        return np.clip(np.zeros(self.dof), self.lower_rad, self.upper_rad)


def tcp_frame(offset_mm=(0.0, 0.0, 0.0), rpy_deg=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """The TCP in the tool link's frame from an offset and URDF roll-pitch-yaw angles.

    Args:
        offset_mm: (3,) the TCP origin in the tool link's frame, mm.
        rpy_deg: (3,) roll, pitch, yaw in degrees about the tool link's fixed x, y, z axes (the
            URDF ``rpy`` convention: R = Rz(yaw) Ry(pitch) Rx(roll)).

    Returns:
        ((3,) offset in mm, (3, 3) rotation).
    """
    from scipy.spatial.transform import Rotation

    offset = check_array(offset_mm, "tcp_offset_mm", (3,))
    rpy = check_array(rpy_deg, "tcp_rpy_deg", (3,))
    return offset, Rotation.from_euler("xyz", rpy, degrees=True).as_matrix()


def load_arm(world: World, urdf: str | os.PathLike = DEFAULT_URDF, tool_link: str = "tcp",
             base_position_mm=(0.0, 0.0, 0.0), base_orientation_xyzw=(0.0, 0.0, 0.0, 1.0), *,
             home_rad=None, tcp_offset_mm=(0.0, 0.0, 0.0), tcp_rpy_deg=(0.0, 0.0, 0.0)) -> Arm:
    """Load a serial arm URDF with a fixed base and find the chain from its base to ``tool_link``.

    Args:
        world: the PyBullet world.
        urdf: URDF path (any 6- or 7-axis arm, e.g. pybullet_data's ``kuka_iiwa/model.urdf``).
        tool_link: name of the link the tool is on (``tcp``, the nozzle tip, for the built-in
            arm; e.g. ``lbr_iiwa_link_7``, the KUKA's flange, with a TCP offset).
        base_position_mm: (3,) base link origin, world frame, mm.
        base_orientation_xyzw: (4,) base orientation quaternion (x, y, z, w).
        home_rad: (dof,) seed for the first IK sample (clipped into the limits); None = the
            IK searches for one (:func:`cell.startpose.find_start`). The same for every URDF:
            nothing depends on the file's path.
        tcp_offset_mm: (3,) the TCP in the tool link's frame, mm (a nozzle on a bare flange).
        tcp_rpy_deg: (3,) the TCP's turn in the tool link's frame, degrees (:func:`tcp_frame`).

    Returns:
        Arm, with joints set to ``home_rad`` (or :attr:`Arm.reference_rad`).

    Raises:
        RobotModelError: missing/unloadable file, no link named ``tool_link`` (the message lists
            the links there are), fewer than 6 joints on the chain, a joint with a zero velocity
            or effort limit, or lower >= upper.
        InputError: a base pose that is not finite or not a unit quaternion.
    """
    urdf = Path(urdf)
    if not urdf.is_file():
        raise RobotModelError(f"{urdf}: no such URDF file")
    base_position_mm = check_array(base_position_mm, "base_position_mm", (3,))
    quat = check_unit_quaternion(base_orientation_xyzw, "base_orientation_xyzw")
    tcp = tcp_frame(tcp_offset_mm, tcp_rpy_deg)
    try:
        body = world.load_urdf(urdf, base_position_mm, quat.tolist(), fixed=True,
                               inertia_from_file=True)
        _repair_inertia(world, body, urdf)
    except InputError as exc:
        raise RobotModelError(str(exc)) from None
    try:
        return _make_arm(world, body, urdf, tool_link, base_position_mm, quat, home_rad, tcp)
    except Exception:
        world.remove(body)
        raise


def _repair_inertia(world: World, body: int, urdf: Path) -> None:
    """Links whose URDF inertia is a placeholder get the inertia of their collision shapes.

    Two kinds are met in pybullet_data's arms: a tensor that breaks the triangle inequality,
    which PyBullet zeroes (``xarm6_robot.urdf``: link2, link3; a link with mass and no inertia
    makes the joint solver shake the links after it: TCP speed 950 mm/s against 14 commanded),
    and one tensor copied onto links of different masses (``panda.urdf``: 0.1 kg m^2 on every
    link, a 0.2 kg hand link then turning as if it were 0.7 m long, beyond what its 12 N m
    motors can follow: 10 mm of tracking error). The masses stay the URDF's.
    """
    n = len(world.joint_infos(body))
    links = [k for k in range(-1, n) if world.has_collision_shape(body, k)]
    inertia = {k: world.inertia(body, k) for k in links}
    massive = [k for k in links if inertia[k][0] > 0]
    bad = [k for k in massive if not np.any(inertia[k][1] > 0)]
    copies: dict[tuple, list[int]] = {}
    for k in massive:
        copies.setdefault(tuple(np.round(inertia[k][1], 12)), []).append(k)
    for same in copies.values():
        if len(same) >= 3 and len({round(inertia[k][0], 9) for k in same}) > 1:
            bad += same
    if not bad:
        return
    probe = world.load_urdf(urdf, (0.0, 0.0, -1e5), fixed=True, inertia_from_file=False)
    try:
        for k in sorted(bad):
            world.set_inertia(body, k, world.inertia(probe, k)[1])
    finally:
        world.remove(probe)
    names = [world.base_name(body) if k < 0 else world.joint_infos(body)[k].link_name
             for k in sorted(bad)]
    # a CellWarning: a run lists it with its result (the torques it reports depend on it)
    warnings.warn(f"{urdf.name}: the URDF inertia of {', '.join(names)} is a placeholder (not "
                  "physical, or one tensor for links of different masses): using the inertia of "
                  "the collision shapes", CellWarning, stacklevel=2)


def _make_arm(world, body, urdf, tool_link, base_position_mm, quat, home_rad, tcp) -> Arm:
    infos = world.joint_infos(body)
    links = {info.link_name: info.index for info in infos}
    if tool_link not in links:
        base_name = world.base_name(body)
        if tool_link == base_name:
            raise RobotModelError(f"{urdf}: '{tool_link}' is the fixed base, not a tool link")
        raise RobotModelError(
            f"{urdf}: no link named '{tool_link}'; its links are: "
            + ", ".join([f"{base_name} (base)"] + list(links)))
    tool = links[tool_link]
    chain = []
    j = tool
    while j >= 0:
        chain.append(j)
        j = infos[j].parent_index
    chain.reverse()
    movable = [infos[j] for j in chain if infos[j].kind in ("revolute", "prismatic")]
    if len(movable) < 6:
        raise RobotModelError(f"{urdf}: the chain to '{tool_link}' has {len(movable)} joints; "
                              "a 6-D nozzle pose needs at least 6")
    names = tuple(info.name for info in movable)
    lower = np.array([info.lower for info in movable])
    upper = np.array([info.upper for info in movable])
    effort = np.array([info.effort_limit for info in movable])
    vel = np.array([info.velocity_limit for info in movable])
    for info in movable:
        for what, value in (("velocity", info.velocity_limit), ("effort", info.effort_limit)):
            if not value > 0:
                raise RobotModelError(f"{urdf}: joint '{info.name}' has a {what} limit of "
                                      f"{value}; give <limit {what}=...> a positive value")
        if np.isfinite(info.lower) and not info.lower < info.upper:
            raise RobotModelError(f"{urdf}: joint '{info.name}' has lower limit {info.lower} >= "
                                  f"upper {info.upper}")

    home = None
    if home_rad is not None:
        home = check_array(np.ravel(home_rad), "home_rad", (None,))
        if home.shape != (len(movable),):
            raise InputError(f"home_rad has {home.size} values; the arm has {len(movable)} joints")
        home = np.clip(home, lower, upper)

    # Reach bound: distances between consecutive joint origins (and to the TCP) are fixed along
    # the chain, but for a prismatic joint's travel; the first joint origin beyond joint 1
    # circles joint 1's axis at a fixed radius.
    indices = [info.index for info in movable]
    world.set_joint_positions(body, indices, np.zeros(len(indices)))
    origins, rotations = world.link_poses(body, indices + [tool])
    axis1 = rotations[0] @ np.asarray(movable[0].axis)
    axis1 /= np.linalg.norm(axis1)
    d = origins[1] - origins[0]
    shoulder = origins[0] + axis1 * (d @ axis1)
    reach = np.linalg.norm(origins[1] - shoulder) + np.linalg.norm(np.diff(origins[1:], axis=0),
                                                                    axis=1).sum()
    prismatic = np.array([info.kind == "prismatic" for info in movable])
    reach += to_mm(np.maximum(np.abs(lower), np.abs(upper))[prismatic].sum())  # limits in m
    reach += float(np.linalg.norm(tcp[0]))
    arm = Arm(world, body, urdf, tool_link, tool, tuple(indices), names, lower, upper, vel,
              effort, home, tcp[0], tcp[1], base_position_mm, quat, shoulder, float(reach))
    arm.set_joints(arm.reference_rad if home is None else home)
    logger.info("loaded %s: %d joints, tool '%s', reach bound %.0f mm", urdf.name, arm.dof,
                tool_link, arm.reach_mm)
    return arm


def _joint_rows(arm: Arm, q_rad) -> np.ndarray:
    """(N, dof) joint values from (dof,) or (N, dof)."""
    if np.ndim(q_rad) == 1:
        return check_array(q_rad, "q_rad", (arm.dof,))[None]
    return check_array(q_rad, "q_rad", (None, arm.dof))


def fk(arm: Arm, q_rad) -> tuple[np.ndarray, np.ndarray]:
    """TCP pose for joint configurations, by PyBullet (the arm is left at the last one).

    Args:
        q_rad: (dof,) or (N, dof) joint values in rad.

    Returns:
        ((N, 3) TCP positions in mm, (N, 3, 3) rotations), world frame.
    """
    q = _joint_rows(arm, q_rad)
    pos = np.empty((len(q), 3))
    rot = np.empty((len(q), 3, 3))
    for i, qi in enumerate(q):
        arm.set_joints(qi)
        pos[i], rot[i] = arm.tcp()
    return pos, rot


@functools.lru_cache(maxsize=8)
def _yourdfpy_model(path: str):
    import yourdfpy

    try:
        return yourdfpy.URDF.load(path, load_meshes=False, build_collision_scene_graph=False,
                                  load_collision_meshes=False)
    except Exception as exc:  # yourdfpy raises many kinds
        raise RobotModelError(f"{path}: yourdfpy cannot load this URDF ({exc})") from None


def fk_yourdfpy(arm: Arm, q_rad) -> tuple[np.ndarray, np.ndarray]:
    """TCP pose by yourdfpy from the same URDF and base pose: an independent check of :func:`fk`.

    Args:
        q_rad: (dof,) or (N, dof) joint values in rad (joint order of ``arm.joint_names``).

    Returns:
        ((N, 3) TCP positions in mm, (N, 3, 3) rotations), world frame.
    """
    from scipy.spatial.transform import Rotation

    q = _joint_rows(arm, q_rad)
    model = _yourdfpy_model(str(arm.urdf))
    base = np.eye(4)  # yourdfpy's transforms are in the URDF's metres
    base[:3, :3] = Rotation.from_quat(arm.base_orientation_xyzw).as_matrix()
    base[:3, 3] = to_m(arm.base_position_mm)
    pos = np.empty((len(q), 3))
    rot = np.empty((len(q), 3, 3))
    for i, qi in enumerate(q):
        model.update_cfg(dict(zip(arm.joint_names, qi.tolist(), strict=True)))
        t = base @ model.get_transform(frame_to=arm.tool_link, frame_from=model.base_link)
        pos[i] = to_mm(t[:3, 3]) + t[:3, :3] @ arm.tcp_offset_mm
        rot[i] = t[:3, :3] @ arm.tcp_rotation
    return pos, rot


def check_reach(arm: Arm, positions_mm, *, what: str = "knot") -> None:
    """Cheap pre-check: every target lies inside the arm's reach sphere.

    Raises:
        ReachError: for the first target outside (``index``, ``reason="out of reach"``).
    """
    p = check_points(positions_mm, "positions_mm")
    dist = np.linalg.norm(p - arm.shoulder_mm, axis=1)
    bad = np.flatnonzero(dist > arm.reach_mm)
    if bad.size:
        i = int(bad[0])
        raise ReachError(
            f"{what} {i} at ({p[i, 0]:.1f}, {p[i, 1]:.1f}, {p[i, 2]:.1f}) mm is out of reach: "
            f"{dist[i]:.0f} mm from the shoulder, beyond the arm's reach of {arm.reach_mm:.0f} mm"
            + (f" ({bad.size} {what}s in all)" if bad.size > 1 else ""),
            index=i, reason="out of reach")
