"""The arm and its station: URDF models, FK (PyBullet vs yourdfpy), TCP offsets, inertia, reach,
the stand."""

from __future__ import annotations

import shutil
import warnings

import numpy as np
import pytest
from robot_cases import KUKA, LAYOUT, PANDA, XARM, rim_loop
from scipy.spatial.transform import Rotation

from cell.arm import DEFAULT_URDF, check_reach, fk, fk_yourdfpy, load_arm, tcp_frame
from cell.errors import CellWarning, InputError, ReachError, RobotModelError
from cell.station import CellLayout, load_station


@pytest.mark.parametrize("urdf, tool, offset, rpy", [
    (DEFAULT_URDF, "tcp", (0, 0, 0), (0, 0, 0)),
    (KUKA, "lbr_iiwa_link_7", (0, 0, 0), (0, 0, 0)),
    (KUKA, "lbr_iiwa_link_7", (10.0, -20.0, 150.0), (30.0, -45.0, 60.0)),  # a nozzle, turned
])
def test_fk_pybullet_agrees_with_yourdfpy(world, rng, urdf, tool, offset, rpy):
    quat = Rotation.from_euler("xyz", [10, -20, 70], degrees=True).as_quat()
    arm = load_arm(world, urdf, tool, (123.0, -456.0, 78.0), quat, tcp_offset_mm=offset,
                   tcp_rpy_deg=rpy)
    lo = np.where(np.isfinite(arm.lower_rad), arm.lower_rad, -np.pi)
    hi = np.where(np.isfinite(arm.upper_rad), arm.upper_rad, np.pi)
    q = rng.uniform(lo, hi, (60, arm.dof))
    p_pb, r_pb = fk(arm, q)
    p_yd, r_yd = fk_yourdfpy(arm, q)
    assert np.abs(p_pb - p_yd).max() <= 1e-3  # 1e-6 m, in mm
    assert np.abs(r_pb - r_yd).max() <= 1e-6


def test_the_built_in_arm_is_the_indy7_with_its_valve(world):
    arm = load_arm(world)
    assert arm.urdf.name == "indy7.urdf" and arm.tool_link == "tcp"
    assert arm.home_rad is None  # no home: the IK searches for the start (cell.startpose)
    np.testing.assert_allclose(arm.joints(), arm.reference_rad, atol=1e-12)  # loaded at zero
    assert arm.dof == 6 and arm.joint_names == tuple(f"joint{k}" for k in range(6))
    np.testing.assert_allclose(np.degrees(arm.upper_rad), [175] * 5 + [215])
    np.testing.assert_allclose(np.degrees(arm.velocity_limit), [150, 150, 150, 180, 180, 180])
    # stretched straight up the valve puts the nozzle tip 80 mm beyond the flange (1327.5 mm
    # up) and 150 mm off its axis, pointing across it (tests/test_indy7.py measures the chain)
    p, r = fk(arm, np.zeros(6))
    np.testing.assert_allclose(p[0], [-150.0, -186.5, 1327.5 + 80.0], atol=1e-3)
    np.testing.assert_allclose(r[0], [[0, 0, -1], [0, 1, 0], [1, 0, 0]], atol=1e-6)
    assert arm.reach_mm >= np.linalg.norm(p[0] - arm.shoulder_mm)
    # FK leaves the arm at the last configuration, which reads back as set
    q = np.array([0.1, 0.9, 1.2, -0.4, 0.8, 0.3])
    p_q = fk(arm, q)[0][0]
    np.testing.assert_allclose(arm.joints(), q, atol=1e-12)
    np.testing.assert_allclose(arm.tcp()[0], p_q, atol=1e-9)


def test_a_tcp_offset_on_a_bare_flange_is_the_nozzle_link_of_the_urdf(world):
    # the built-in valve is a chain of fixed links from the flange to the tip: the same TCP given
    # as an offset and a turn from the flange (URDF rpy: about fixed x, then y, then z) is that
    # link, at any configuration
    tip = load_arm(world)
    flange = load_arm(world, DEFAULT_URDF, "flange", tcp_offset_mm=(-150.0, 0.0, 80.0),
                      tcp_rpy_deg=(0.0, -90.0, 0.0))
    q = np.random.default_rng(3).uniform(-2, 2, (20, 6))
    (pa, ra), (pb, rb) = fk(tip, q), fk(flange, q)
    np.testing.assert_allclose(pb, pa, atol=1e-3)
    np.testing.assert_allclose(rb, ra, atol=1e-6)
    offset, rot = tcp_frame((1.0, 2.0, 3.0), (90.0, 0.0, 90.0))
    np.testing.assert_allclose(rot, [[0, 0, 1], [1, 0, 0], [0, 1, 0]], atol=1e-12)  # Rz Ry Rx
    # the reach bound covers the offset TCP
    far = np.linalg.norm(fk(flange, q)[0] - flange.shoulder_mm, axis=1).max()
    assert far <= flange.reach_mm


def test_urdf_inertia_placeholders_are_replaced_and_real_ones_kept(world):
    # xarm6: PyBullet zeroes link2's and link3's tensors (they break the triangle inequality);
    # panda: 0.1 kg m^2 on every link whatever its mass
    for urdf, tool, fixed in ((XARM, "link6", ("link2", "link3")),
                              (PANDA, "panda_hand", ("panda_link1", "panda_link7"))):
        with pytest.warns(CellWarning, match=r"URDF inertia of .*placeholder"):  # said, not silent
            arm = load_arm(world, urdf, tool)
        names = {j.link_name: j.index for j in world.joint_infos(arm.body)}
        for name in fixed:
            mass, moments = world.inertia(arm.body, names[name])
            assert mass > 0 and np.all(moments > 0) and moments.max() < 0.05, name
    # the Indy7's published tensors and the KUKA's stay as the URDF gives them, with nothing said
    with warnings.catch_warnings():
        warnings.simplefilter("error", CellWarning)
        indy = load_arm(world)
        kuka = load_arm(world, KUKA, "lbr_iiwa_link_7")
    assert world.inertia(indy.body, 1)[1].max() == pytest.approx(0.17272, abs=1e-6)  # link2: iyy
    np.testing.assert_allclose(world.inertia(kuka.body, 0)[1], [0.1, 0.09, 0.02], atol=1e-9)


def test_a_copy_of_a_urdf_is_the_same_arm(world, tmp_path):
    copy = tmp_path / "elsewhere" / "my_arm.urdf"
    copy.parent.mkdir()
    shutil.copy(DEFAULT_URDF, copy)
    a, b = load_arm(world, DEFAULT_URDF), load_arm(world, copy)
    assert a.home_rad is None and b.home_rad is None  # nothing chosen by the file's path
    for name in ("lower_rad", "upper_rad", "velocity_limit", "effort_limit", "shoulder_mm"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert a.reach_mm == b.reach_mm and a.joint_names == b.joint_names


def test_missing_tool_link_names_the_link_and_lists_the_links(world):
    with pytest.raises(RobotModelError, match=r"no link named 'wrist'.*link0 \(base\), "
                                              r"link1, .*nozzle, tcp"):
        load_arm(world, DEFAULT_URDF, "wrist")
    with pytest.raises(RobotModelError, match="'link0' is the fixed base"):
        load_arm(world, DEFAULT_URDF, "link0")
    with pytest.raises(RobotModelError, match="no such URDF file"):
        load_arm(world, "no/such/arm.urdf")
    n = len(world.bodies())
    with pytest.raises(InputError, match="orientation_xyzw must be a unit quaternion"):
        load_arm(world, DEFAULT_URDF, base_orientation_xyzw=(0.0, 0.0, 0.0, 2.0))
    assert len(world.bodies()) == n  # nothing loaded, nothing left behind


def _tiny_urdf(tmp_path, n_joints=6, velocity="1.0"):
    """A chain of n revolute joints (z axes, 0.1 m links) written inline."""
    links = "".join(f'<link name="l{i}"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" '
                    f'ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>'
                    for i in range(n_joints + 1))
    joints = "".join(f'<joint name="j{i}" type="revolute"><parent link="l{i}"/>'
                     f'<child link="l{i + 1}"/><origin xyz="0 0 0.1"/><axis xyz="0 {i % 2} '
                     f'{1 - i % 2}"/><limit lower="-1" upper="1" effort="10" '
                     f'velocity="{velocity if i == 2 else 1.0}"/></joint>'
                     for i in range(n_joints))
    path = tmp_path / "tiny.urdf"
    path.write_text(f'<robot name="tiny">{links}{joints}</robot>')
    return path


def test_bad_models_fail_before_anything_runs(world, tmp_path):
    n = len(world.bodies())
    with pytest.raises(RobotModelError, match="joint 'j2' has a velocity limit of 0"):
        load_arm(world, _tiny_urdf(tmp_path, velocity="0"), "l6")
    with pytest.raises(RobotModelError, match="has 4 joints; a 6-D nozzle pose needs at least 6"):
        load_arm(world, _tiny_urdf(tmp_path, n_joints=4), "l4")
    assert len(world.bodies()) == n  # the failed arms were removed again


def test_tiny_chain_reach_is_the_sum_of_its_links(world, tmp_path):
    arm = load_arm(world, _tiny_urdf(tmp_path), "l6", (10.0, 20.0, 30.0))
    # joint 1 turns about z through the chain's first two joint origins: the shoulder is joint
    # 2's origin (200 mm up), and four 100 mm links follow it to the tool (PyBullet's link
    # frames are single precision: 1e-4 mm)
    np.testing.assert_allclose(arm.shoulder_mm, [10.0, 20.0, 230.0], atol=1e-4)
    assert arm.reach_mm == pytest.approx(400.0, abs=1e-4)
    np.testing.assert_allclose(arm.tcp()[0], [10.0, 20.0, 630.0], atol=1e-4)  # home: zeros


def test_unreachable_knot_fails_before_ik_with_its_index(world):
    arm = load_station(world)
    knots = LAYOUT.sole_to_world(rim_loop(n=43)[0])
    check_reach(arm, knots)  # the station reaches the paper's sole
    knots[17] = [2500.0, 0.0, 25.0]
    knots[30] = [-900.0, 0.0, 25.0]
    with pytest.raises(ReachError, match=r"knot 17 at \(2500.0, 0.0, 25.0\) mm is out of reach"
                                         r".*\(2 knots in all\)") as exc:
        check_reach(arm, knots)
    assert exc.value.index == 17 and exc.value.reason == "out of reach"


def test_station_stands_the_arm_on_its_stand(world):
    layout = CellLayout(base_position_mm=(600.0, -400.0, 0.0), stand_size_mm=(200.0, 300.0, 500.0))
    before = set(world.bodies())
    arm = load_station(world, layout)
    stand = (set(world.bodies()) - before - {arm.body}).pop()
    lo, hi = world.aabb(stand)
    # yaw 90 deg: the stand's x size lies along world y; its top carries the base
    np.testing.assert_allclose(lo, [450.0, -500.0, -500.0], atol=0.1)
    np.testing.assert_allclose(hi, [750.0, -300.0, 0.0], atol=0.1)
    np.testing.assert_allclose(arm.base_position_mm, layout.base_position_mm)
    with pytest.raises(InputError, match="stand_size_mm must be 3 positive sizes"):
        load_station(world, CellLayout(stand_size_mm=(200.0, 0.0, 500.0)))


def test_sole_to_world_turns_and_shifts_at_the_station():
    p = np.array([[100.0, 0.0, 5.0], [0.0, 50.0, 0.0]])
    w, r = LAYOUT.sole_to_world(p, np.stack([np.eye(3)] * 2), offset_xy_mm=(10.0, -20.0),
                                yaw_deg=90.0)
    np.testing.assert_allclose(w, [[810.0, 80.0, 5.0], [760.0, -20.0, 0.0]], atol=1e-9)
    np.testing.assert_allclose(r[0], [[0, -1, 0], [1, 0, 0], [0, 0, 1]], atol=1e-12)
    with pytest.raises(InputError, match=r"Expected points_mm of shape \(N, 3\)"):
        LAYOUT.sole_to_world(np.zeros((4, 2)))
