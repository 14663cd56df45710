"""The paper's robot: urdf/indy7.urdf against Neuromeka's published Indy7 (urdf/README.md).

Limits are read back through PyBullet (what the cell uses); the kinematic distances are measured
on the joint axes that PyBullet's FK places, at random configurations (they are invariants of
the chain), not read from the file; PyBullet's FK is checked against yourdfpy's.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pybullet as pb
import pytest
import yourdfpy
from hypothesis import given, settings
from hypothesis import strategies as st
from robot_cases import rim_loop, sample_loop  # the synthetic rim (tests/ is on sys.path)
from scipy.spatial.transform import Rotation

from cell.arm import fk, fk_yourdfpy, load_arm
from cell.execute import execute
from cell.ik import solve_ik
from cell.station import CellLayout, load_station
from cell.toolframes import nozzle_down, tool_rotations
from cell.world import World, to_mm

INDY7 = Path(__file__).resolve().parents[1] / "urdf" / "indy7.urdf"
# The station recommended in urdf/README.md: arm6's layout, and a home pose (nozzle down 60 mm
# above the station) on the IK branch that keeps the arm clear of its stand and 60 deg inside its
# limits; from the zero pose the IK takes a branch that dives into the stand, within 10 deg of a limit.
LAYOUT = CellLayout()
HOME_RAD = (0.22, -1.0, -1.44, 1.74, 1.71, 2.45)


@pytest.fixture(scope="module")
def indy7():
    """Indy7 alone, base at the world origin, in a DIRECT world of its own."""
    with World() as w:
        yield w, load_arm(w, INDY7)


# -- the published numbers ----------------------------------------------------------------------
def test_limits_velocities_and_efforts_are_the_published_ones(indy7):
    _, arm = indy7
    assert arm.joint_names == tuple(f"joint{k}" for k in range(6))
    np.testing.assert_allclose(np.degrees(arm.upper_rad), [175] * 5 + [215], atol=1e-7)
    np.testing.assert_allclose(arm.lower_rad, -arm.upper_rad)
    np.testing.assert_allclose(np.degrees(arm.velocity_limit), [150] * 3 + [180] * 3, atol=1e-6)
    np.testing.assert_allclose(arm.effort_limit, [431.97, 431.97, 197.23, 79.79, 79.79, 79.79])


def test_masses_are_neuromekas_and_inertias_physical():
    links = {link.name: link.inertial for link in
             yourdfpy.URDF.load(str(INDY7), load_meshes=False).robot.links}
    arm = [f"link{k}" for k in range(7)]
    assert sum(links[n].mass for n in arm) == pytest.approx(26.381, abs=1e-3)  # data sheet: ~27 kg
    assert sum(i.mass for n, i in links.items() if n not in arm) == pytest.approx(1.022, abs=1e-3)
    for name, inertial in links.items():
        ev = np.linalg.eigvalsh(inertial.inertia)
        assert ev[0] > 0 and ev[0] + ev[1] >= ev[2] * (1 - 1e-9), name  # a real body's tensor


# -- FK -------------------------------------------------------------------------------------------
def test_fk_agrees_with_yourdfpy_at_zero_and_random_configurations(world, rng):
    quat = Rotation.from_euler("xyz", [10, -20, 70], degrees=True).as_quat()
    arm = load_arm(world, INDY7, "tcp", (123.0, -456.0, 78.0), quat)
    q = np.vstack([np.zeros(6), rng.uniform(arm.lower_rad, arm.upper_rad, (40, 6))])
    p_pb, r_pb = fk(arm, q)
    p_yd, r_yd = fk_yourdfpy(arm, q)
    # PyBullet hands link states back in single precision (1.4075 m reads 1.4075000286 m):
    # measured 6e-5 mm here and on arm6; 1e-3 mm is the bound test_robot uses
    assert np.abs(p_pb - p_yd).max() <= 1e-3
    assert np.abs(r_pb - r_yd).max() <= 1e-6


def test_stretched_straight_up_the_nozzle_tip_is_where_the_chain_puts_it(indy7):
    _, arm = indy7
    p, r = fk(arm, np.zeros(6))
    # flange 1327.5 mm up (299.5 + 450 + 350 + 168 + 60), 186.5 mm to the side (109 - 30.5 - 75
    # + 114 + 69); the valve puts the tip 80 mm beyond it and 150 mm off its axis
    np.testing.assert_allclose(p[0], [-150.0, -186.5, 1327.5 + 80.0], atol=1e-3)
    np.testing.assert_allclose(r[0], [[0, 0, -1], [0, 1, 0], [1, 0, 0]], atol=1e-6)
    assert arm.reach_mm >= np.linalg.norm(p[0] - arm.shoulder_mm)


def _axes(arm, q):
    """World-frame joint axes at q by PyBullet's FK: (6, 3) points, (6, 3) unit directions, and
    the flange origin (3,), mm."""
    arm.set_joints(q)
    cid = arm.client
    flange = next(j for j in range(pb.getNumJoints(arm.body, physicsClientId=cid))
                  if pb.getJointInfo(arm.body, j, physicsClientId=cid)[12] == b"flange")
    states = pb.getLinkStates(arm.body, list(arm.joint_indices) + [flange],
                              computeForwardKinematics=1, physicsClientId=cid)
    points = to_mm([s[4] for s in states])
    dirs = np.array([Rotation.from_quat(s[5]).as_matrix()[:, 2] for s in states[:-1]])
    return points[:-1], dirs, points[-1]


def _feet(p1, d1, p2, d2):
    """The points of two non-parallel lines that are closest to each other."""
    n = np.cross(d1, d2)
    w = p2 - p1
    s = np.dot(np.cross(w, d2), n) / np.dot(n, n)
    t = np.dot(np.cross(w, d1), n) / np.dot(n, n)
    return p1 + s * d1, p2 + t * d2


joint_values = st.lists(st.floats(-3.0, 3.0), min_size=6, max_size=6).map(np.array)


@settings(max_examples=40, deadline=None)
@given(q=joint_values)
def test_key_distances_measured_on_the_axes_at_any_configuration(indy7, q):
    _, arm = indy7
    p, d, flange = _axes(arm, q)
    on_j1, _ = _feet(p[0], d[0], p[1], d[1])
    base_up = Rotation.from_quat(arm.base_orientation_xyzw).as_matrix()[:, 2]
    assert (on_j1 - arm.base_position_mm) @ base_up == pytest.approx(299.5, abs=1e-3)  # shoulder
    assert abs(d[1] @ d[2]) == pytest.approx(1.0, abs=1e-9)  # J2 and J3 parallel: upper arm
    assert np.linalg.norm(np.cross(p[2] - p[1], d[1])) == pytest.approx(450.0, abs=1e-3)
    j3j4, j4j5, j5j6 = (_feet(p[k], d[k], p[k + 1], d[k + 1]) for k in (2, 3, 4))
    assert np.linalg.norm(j4j5[0] - j3j4[1]) == pytest.approx(267.0 + 83.0, abs=1e-3)  # elbow
    assert np.linalg.norm(j5j6[0] - j4j5[1]) == pytest.approx(183.0, abs=1e-3)  # offset wrist
    assert np.linalg.norm(p[5] - j5j6[1]) == pytest.approx(168.0, abs=1e-3)  # wrist -> J6
    assert (flange - p[5]) @ d[5] == pytest.approx(60.0, abs=1e-3)  # J6 frame -> flange
    assert np.linalg.norm(np.cross(flange - p[5], d[5])) < 1e-3


def test_with_j5_at_zero_the_j4_and_j6_axes_are_parallel_183_mm_apart(indy7):
    _, arm = indy7
    p, d, _ = _axes(arm, [0.3, -0.7, 1.1, 0.4, 0.0, -0.9])
    assert d[3] @ d[5] == pytest.approx(1.0, abs=1e-9)
    assert np.linalg.norm(np.cross(p[5] - p[3], d[3])) == pytest.approx(183.0, abs=1e-3)


# -- a drop-in for the cell ----------------------------------------------------------------------
def test_the_recommended_station_follows_the_rim_clear_of_its_stand():
    with World() as w:
        arm = load_station(w, LAYOUT, INDY7, home_rad=HOME_RAD)
        stand = arm.body - 1  # load_station creates the stand just before the arm
        t, pos, _ = sample_loop(rim_loop()[0])
        p_w, r_w = LAYOUT.sole_to_world(pos, nozzle_down(len(pos)))
        jt = solve_ik(arm, p_w, r_w, t_s=t)
        assert jt.position_residual_mm.max() <= 0.05 and jt.orientation_residual_deg.max() <= 0.1
        assert jt.velocity_ratio < 0.5 and not jt.slowed
        margin = np.minimum(jt.q_rad - arm.lower_rad, arm.upper_rad - jt.q_rad).min()
        assert np.degrees(margin) > 30  # far from every joint limit
        for q in jt.q_rad[::250]:  # the links above link0 (which stands on it) stay 5 cm off
            arm.set_joints(q)
            near = pb.getClosestPoints(arm.body, stand, 0.05, physicsClientId=w.client)
            assert [c[3] for c in near if c[3] != -1] == []
        log = execute(w, arm, jt)
        assert log.error_max_mm < 0.3 and log.error_mean_mm < 0.15
        cruise = log.speed_mm_s[(log.t_s > 0.5) & (log.t_s < log.t_s[-1] - 0.5)]
        assert abs(cruise.mean() - 100.0) < 0.5 and cruise.max() < 102.0
        # a sole 60 mm larger than the paper's, the nozzle tilted 20 deg and leading 10 deg
        pts, tan, nrm = rim_loop(a=175.0, b=82.5, n=120)
        phase = np.arange(0.0, 120.0, 0.25)
        rot = tool_rotations(nrm, tan, phase, tilt_deg=20, lead_deg=10)
        pos = np.column_stack([np.interp(phase, np.arange(121), np.append(pts[:, k], pts[0, k]))
                               for k in range(3)]) + [0.0, 0.0, 10.0]
        big = solve_ik(arm, *LAYOUT.sole_to_world(pos, rot), t_s=phase * 0.05)
        assert big.position_residual_mm.max() <= 0.05 and big.orientation_residual_deg.max() <= 0.1
        assert not big.slowed
