"""The robot station: where the sole stops and where the arm stands, and building it in a world.

The layout is a frozen dataclass, :class:`CellLayout` (not a URDF): the station's world x, the
arm base pose and a box stand under it, all in the *world frame* (the conveyor's: belt surface
z = 0, +x belt travel, origin on the scanner's laser plane), mm. This module imports only numpy
at module level (the CLI builds options from the dataclass); scipy and the arm load when used.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .checks import check_array, check_number, check_points, check_rotations, check_unit_quaternion
from .errors import InputError

if TYPE_CHECKING:
    from .arm import Arm
    from .profile import RobotProfile
    from .world import World

__all__ = ["CellLayout", "load_station", "load_profile"]


@dataclass(frozen=True)
class CellLayout:
    """Where the robot station is in the world frame (mm, quaternion x, y, z, w).

    The sole stops centred at ``(station_x_mm, 0, 0)`` with its sole frame parallel to the world
    frame (heel toward -x). The arm stands beside the belt on the -y side, on a box stand whose
    top carries the base at belt height; its base x axis faces the belt. The base is 180 mm
    upstream of the station because the built-in Indy7's side-mounted valve puts the nozzle tip
    180 mm beyond the wrist along the flange axis, which points downstream (+x) when the nozzle
    points down with the TCP x axis along +x: so the wrist works over the middle of the sole,
    about 450 mm out from the base. An arm with an inline nozzle (a TCP offset along its flange
    axis) works with its base across from the station instead: ``base_position_mm`` =
    ``(station_x_mm, -450, 0)``.

    Attributes:
        station_x_mm: world x where the sole is glued (downstream of the scanner at x = 0).
        base_position_mm: (3,) arm base link origin, world frame.
        base_orientation_xyzw: (4,) arm base orientation, world frame (yaw +90 deg: base x = +y,
            toward the belt).
        stand_size_mm: (3,) box stand under the base (x, y, z sizes); its top is at the base.
    """

    station_x_mm: float = 800.0
    base_position_mm: tuple[float, float, float] = (620.0, -450.0, 0.0)
    base_orientation_xyzw: tuple[float, float, float, float] = (0.0, 0.0, math.sqrt(0.5),
                                                                math.sqrt(0.5))
    stand_size_mm: tuple[float, float, float] = (250.0, 250.0, 750.0)

    def __post_init__(self):
        put = object.__setattr__
        check_number(self.station_x_mm, "layout.station_x_mm")
        put(self, "base_position_mm",
            tuple(check_array(self.base_position_mm, "layout.base_position_mm", (3,)).tolist()))
        put(self, "base_orientation_xyzw", tuple(check_unit_quaternion(
            self.base_orientation_xyzw, "layout.base_orientation_xyzw").tolist()))
        size = check_array(self.stand_size_mm, "layout.stand_size_mm", (3,))
        if not (size > 0).all():
            raise InputError(f"layout.stand_size_mm must be 3 positive sizes, got {size.tolist()}")
        put(self, "stand_size_mm", tuple(size.tolist()))

    def sole_to_world(self, points_mm, rotations=None, *, offset_xy_mm=(0.0, 0.0),
                      yaw_deg: float = 0.0):
        """Carry points (and rotations) from the sole frame to the world frame at the station.

        Args:
            points_mm: (N, 3) points in the sole frame, mm.
            rotations: optional (N, 3, 3) frames in the sole frame.
            offset_xy_mm: the sole's offset from the station centre on the belt, mm.
            yaw_deg: the sole's yaw on the belt, degrees about +z.

        Returns:
            (N, 3) world points, or ((N, 3), (N, 3, 3)) when rotations are given.
        """
        from scipy.spatial.transform import Rotation

        p = check_points(points_mm, "points_mm")
        rz = Rotation.from_euler("z", yaw_deg, degrees=True)
        origin = np.array([self.station_x_mm + offset_xy_mm[0], offset_xy_mm[1], 0.0])
        out = rz.apply(p) + origin
        if rotations is None:
            return out
        r = check_rotations(rotations, len(p))
        return out, np.einsum("ij,njk->nik", rz.as_matrix(), r)


def load_station(world: World, layout: CellLayout | None = None,
                 urdf: str | os.PathLike | None = None, tool_link: str = "tcp",
                 **kwargs) -> Arm:
    """Add the stand (a static box) and the arm on it at ``layout``'s base pose.

    Args:
        world: the PyBullet world.
        layout: the station (default :class:`CellLayout`).
        urdf: the arm's URDF (default :data:`cell.arm.DEFAULT_URDF`, the built-in Indy7).
        tool_link: the URDF link the tool is on.
        **kwargs: go to :func:`cell.arm.load_arm` (``home_rad``, ``tcp_offset_mm``,
            ``tcp_rpy_deg``).

    Returns:
        the Arm, standing on the stand (its ``mount``).
    """
    import dataclasses

    from .arm import DEFAULT_URDF, load_arm

    layout = layout or CellLayout()
    size = np.asarray(layout.stand_size_mm, dtype=float)
    if size.shape != (3,) or not np.all(size > 0):
        raise InputError(f"stand_size_mm must be 3 positive sizes, got {layout.stand_size_mm}")
    centre = np.asarray(layout.base_position_mm, dtype=float) - [0.0, 0.0, size[2] / 2]
    stand = world.add_box(size, centre, layout.base_orientation_xyzw)
    arm = load_arm(world, DEFAULT_URDF if urdf is None else urdf, tool_link,
                   layout.base_position_mm, layout.base_orientation_xyzw, **kwargs)
    return dataclasses.replace(arm, mount=stand)


def load_profile(world: World, profile: RobotProfile, layout: CellLayout | None = None) -> Arm:
    """The station with the arm of a robot profile: its URDF, tool link, TCP and home."""
    return load_station(world, layout, profile.urdf, profile.tool_link, home_rad=profile.home_rad,
                        tcp_offset_mm=profile.tcp_offset_mm, tcp_rpy_deg=profile.tcp_rpy_deg)
