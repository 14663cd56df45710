"""Shared robot test problems: a sole-like rim loop, its 1 kHz sampling, the rim solved on a station."""

from __future__ import annotations

import os

import numpy as np
import pybullet_data

from cell.ik import solve_ik
from cell.station import CellLayout, load_station
from cell.toolframes import nozzle_down

KUKA = os.path.join(pybullet_data.getDataPath(), "kuka_iiwa", "model.urdf")
XARM = os.path.join(pybullet_data.getDataPath(), "xarm", "xarm6_robot.urdf")
PANDA = os.path.join(pybullet_data.getDataPath(), "franka_panda", "panda.urdf")
LAYOUT = CellLayout()


def rim_loop(a=145.0, b=52.5, z=25.0, p=4.0, n=400):
    """A 290 x 105 mm rounded rectangle (superellipse |x/a|^p + |y/b|^p = 1) at height z in the
    sole frame, counter-clockwise from the heel (-a, 0): (n, 3) points, tangents, normals (up)."""
    th = np.linspace(0, 2 * np.pi, n, endpoint=False) + np.pi
    c, s = np.cos(th), np.sin(th)
    pts = np.column_stack([a * np.sign(c) * np.abs(c) ** (2 / p),
                           b * np.sign(s) * np.abs(s) ** (2 / p), np.full(n, z)])
    tan = np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    return pts, tan, np.tile([0.0, 0.0, 1.0], (n, 1))


def sample_loop(loop, speed=100.0, accel=1000.0, rate=1000.0):
    """The closed loop traversed at ``speed`` (mm/s) with raised-cosine ramps from and to rest,
    sampled at ``rate``: (t (N,), positions (N, 3), knot phase (N,))."""
    closed = np.vstack([loop, loop[:1]])
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    ramp = 2 * speed / accel
    total = s[-1] / speed + ramp
    t = np.arange(0.0, total, 1 / rate)

    def ramp_dist(u):
        return speed * ramp * (u - np.sin(np.pi * u) / np.pi) / 2

    d = np.where(t < ramp, ramp_dist(np.clip(t / ramp, 0, 1)), speed * (t - ramp / 2))
    d = np.where(t > total - ramp, s[-1] - ramp_dist(np.clip((total - t) / ramp, 0, 1)), d)
    pos = np.column_stack([np.interp(d, s, closed[:, k]) for k in range(3)])
    return t, pos, np.interp(d, s, np.arange(len(closed)))


def solved_rim(world):
    """The default station in ``world`` and the synthetic rim solved on it (nozzle down):
    (arm, joint trajectory)."""
    arm = load_station(world)
    t, pos, _ = sample_loop(rim_loop()[0])
    p_w, r_w = LAYOUT.sole_to_world(pos, nozzle_down(len(pos)))
    return arm, solve_ik(arm, p_w, r_w, t_s=t)


def arm_profiles():
    """The arms the cell is tested with, as a user would set them up: {name: (RobotProfile,
    CellLayout)}. The built-in Indy7 carries its valve (TCP link ``tcp``); pybullet_data's arms
    get a 100-150 mm nozzle on their bare flange and a base across from the station (the
    wrist works above the tip); the xarm6 needs servos that follow the velocity fully."""
    from cell.profile import RobotProfile

    def across(y):
        return CellLayout(base_position_mm=(LAYOUT.station_x_mm, y, 0.0))

    return {
        "indy7": (RobotProfile(), LAYOUT),
        "kuka_iiwa": (RobotProfile(urdf=KUKA, tool_link="lbr_iiwa_link_7",
                                   tcp_offset_mm=(0.0, 0.0, 150.0)), across(-600.0)),
        "xarm6": (RobotProfile(urdf=XARM, tool_link="link6", tcp_offset_mm=(0.0, 0.0, 100.0),
                               velocity_gain=1.0), across(-400.0)),
        "panda": (RobotProfile(urdf=PANDA, tool_link="panda_hand",
                               tcp_offset_mm=(0.0, 0.0, 150.0)), across(-550.0)),
    }
