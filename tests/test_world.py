"""The PyBullet world: boxes, bounding boxes, body listing, joints, the top-view camera, and the
architecture rule that only world.py and ik.py call PyBullet."""

from __future__ import annotations

import ast
from pathlib import Path

import numpy as np
import pytest
import trimesh

from cell.errors import InputError

CELL = Path(__file__).resolve().parents[1] / "cell"


def test_box_bounds_and_listing(world):
    assert world.bodies() == []
    a = world.add_box((200.0, 100.0, 20.0), (810.0, 5.0, 10.0))
    b = world.add_box((50.0, 50.0, 50.0), (0.0, 0.0, 0.0), (0.0, 0.0, np.sqrt(0.5), np.sqrt(0.5)))
    assert world.bodies() == [a, b]
    lo, hi = world.aabb(a)
    np.testing.assert_allclose(lo, [710.0, -45.0, 0.0], atol=0.1)
    np.testing.assert_allclose(hi, [910.0, 55.0, 20.0], atol=0.1)
    [(size, centre, quat)] = world.collision_boxes(a)
    np.testing.assert_allclose(size, [200.0, 100.0, 20.0], atol=1e-9)
    np.testing.assert_allclose(centre, 0.0, atol=1e-9)  # in the body's own frame
    np.testing.assert_allclose(quat, [0, 0, 0, 1], atol=1e-12)
    world.remove(b)
    assert world.bodies() == [a]
    with pytest.raises(InputError, match="box size must be 3 positive lengths"):
        world.add_box((1.0, 0.0, 1.0), (0.0, 0.0, 0.0))


def test_joint_infos_report_the_urdf(world, tmp_path):
    path = tmp_path / "two.urdf"
    inertial = ('<inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" '
                'iyz="0" izz="0.01"/></inertial>')
    path.write_text(
        f'<robot name="two"><link name="base">{inertial}</link><link name="a">{inertial}</link>'
        f'<link name="b">{inertial}</link>'
        '<joint name="ja" type="revolute"><parent link="base"/><child link="a"/>'
        '<origin xyz="0 0 0.2"/><axis xyz="0 1 0"/>'
        '<limit lower="-1.5" upper="2.0" effort="30" velocity="2.5"/></joint>'
        '<joint name="jb" type="continuous"><parent link="a"/><child link="b"/>'
        '<origin xyz="0.1 0 0"/><axis xyz="1 0 0"/><limit effort="5" velocity="4"/></joint>'
        '</robot>')
    body = world.load_urdf(path, (100.0, 0.0, 0.0))
    ja, jb = world.joint_infos(body)
    assert (ja.name, ja.kind, ja.link_name, ja.parent_index) == ("ja", "revolute", "a", -1)
    assert (ja.lower, ja.upper, ja.effort_limit, ja.velocity_limit) == (-1.5, 2.0, 30.0, 2.5)
    assert ja.axis == (0.0, 1.0, 0.0)
    assert (jb.kind, jb.parent_index, jb.lower, jb.upper) == ("revolute", 0, -np.inf, np.inf)
    assert world.base_name(body) == "base"
    world.set_joint_positions(body, [0, 1], [np.pi / 2, 0.3])
    np.testing.assert_allclose(world.joint_positions(body, [0, 1]), [np.pi / 2, 0.3])
    pos, rot = world.link_poses(body, [0, 1])
    # ja turns a +90 deg about y: a's x axis (toward b's origin) now points down (-z)
    np.testing.assert_allclose(pos, [[100.0, 0.0, 200.0], [100.0, 0.0, 100.0]], atol=1e-4)
    np.testing.assert_allclose(rot[1][:, 0], [0.0, 0.0, -1.0], atol=1e-6)


def test_top_view_pixels_match_the_rendered_body(world):
    box = trimesh.creation.box((200.0, 100.0, 20.0))
    body = world.add_mesh(box.vertices, box.faces, position_mm=(810.0, 5.0, 10.0))
    size = (400, 300)
    view = world.render_top_view(body, size, margin_mm=15.0)
    assert view.rgb.shape == (300, 400, 3) and view.rgb.dtype == np.uint8
    rows, cols = np.nonzero(view.body == body)
    corners = view.pixels(np.array([[710.0, -45.0, 20.0], [910.0, 55.0, 20.0]]))
    # the box's top corners are the rendered box's pixel extent, +x right and +y up
    assert corners[0, 0] == pytest.approx(cols.min(), abs=1.5)
    assert corners[1, 0] == pytest.approx(cols.max() + 1, abs=1.5)
    assert corners[1, 1] == pytest.approx(rows.min(), abs=1.5)
    assert corners[0, 1] == pytest.approx(rows.max() + 1, abs=1.5)
    # square pixels: 232 x 132 mm (the mesh's bounding box has PyBullet's 1 mm collision margin,
    # then 15 mm each side) widened to 4:3, centred on the box
    np.testing.assert_allclose(view.centre_mm, [810.0, 5.0], atol=1e-6)
    np.testing.assert_allclose(view.half_size_mm, [116.0, 87.0], atol=1e-6)


def test_position_control_reads_the_link_after_every_step(world):
    from cell.arm import DEFAULT_URDF, load_arm

    arm = load_arm(world, DEFAULT_URDF)
    q0 = np.array([0.3, -1.1, -1.25, 1.9, 1.87, 2.4])  # nozzle down over the station
    arm.set_joints(q0)
    m = 200
    targets = q0 + np.linspace(0.0, 0.1, m)[:, None] * np.r_[1.0, 0, 0, 0, 0, 0]
    rates = np.gradient(targets, world.timestep_s, axis=0)
    seen = []
    pos, quat, vel, wall = world.run_position_control(
        arm.body, arm.joint_indices, arm.tool_index, targets, rates, arm.effort_limit, 0.1, 0.3,
        on_step=lambda i, t, p, r, v: seen.append((i, t, p)))
    assert pos.shape == vel.shape == (m, 3) and quat.shape == (m, 4) and wall > 0
    assert [s[0] for s in seen] == list(range(m))
    assert seen[-1][1] == pytest.approx(m * world.timestep_s)
    np.testing.assert_allclose(seen[50][2], pos[50])
    np.testing.assert_allclose(pos[-1], arm.tcp()[0], atol=1e-9)  # the arm is where it was read
    np.testing.assert_allclose(np.linalg.norm(quat, axis=1), 1.0, atol=1e-6)
    # joint 1 turns the TCP about the vertical axis through the base: speed = radius * rate
    radius = np.linalg.norm((pos[-1] - arm.base_position_mm)[:2])
    speed = np.linalg.norm(vel[m // 2])
    assert speed == pytest.approx(radius * 0.1 / (m * world.timestep_s), rel=0.05)


def test_closest_points_between_bodies_and_links(world):
    a = world.add_box((100.0, 100.0, 100.0), (0.0, 0.0, 0.0))
    b = world.add_box((20.0, 20.0, 20.0), (0.0, 0.0, 50.0 + 7.0 + 10.0))  # 7 mm above a
    cp = world.closest_points(a, b, 10.0)
    assert len(cp.distance_mm) >= 1 and cp.distance_mm.min() == pytest.approx(7.0, abs=1e-3)
    np.testing.assert_allclose(cp.position_a_mm[np.argmin(cp.distance_mm)][2], 50.0, atol=1e-3)
    assert cp.link_a.tolist() == cp.link_b.tolist() == [-1] * len(cp.distance_mm)
    assert len(world.closest_points(a, b, 5.0).distance_mm) == 0  # farther than asked
    world.set_pose(b, (0.0, 0.0, 50.0 + 10.0 - 3.0))  # 3 mm into a
    assert world.closest_points(a, b, 1.0).distance_mm.min() == pytest.approx(-3.0, abs=1e-3)
    lo, hi = world.link_aabbs(a, [-1])
    np.testing.assert_allclose([lo[0], hi[0]], [[-50.0] * 3, [50.0] * 3], atol=0.1)
    assert world.has_collision_shape(a)


def test_inertia_and_inverse_dynamics_of_a_pendulum(world, tmp_path):
    # a 2 kg point-like bob 0.5 m out on a horizontal arm: holding it takes m g l = 9.81 N m
    path = tmp_path / "pendulum.urdf"
    path.write_text(
        '<robot name="p"><link name="base"/><link name="bob"><inertial><origin xyz="0.5 0 0"/>'
        '<mass value="2"/><inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-4"/>'
        '</inertial></link><joint name="j" type="revolute"><parent link="base"/>'
        '<child link="bob"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="50" '
        'velocity="2"/></joint></robot>')
    body = world.load_urdf(path, inertia_from_file=True)
    mass, moments = world.inertia(body, 0)
    assert mass == 2.0 and moments == pytest.approx([1e-4] * 3)
    tau = world.inverse_dynamics(body, [0.0], [0.0], [0.0])
    assert abs(tau[0]) == pytest.approx(2.0 * 9.81 * 0.5, rel=1e-6)
    tau = world.inverse_dynamics(body, [np.pi / 2], [0.0], [3.0])  # hanging: I alpha only
    assert abs(tau[0]) == pytest.approx((2.0 * 0.25 + 1e-4) * 3.0, rel=1e-3)
    world.set_inertia(body, 0, [0.3, 0.2, 0.1])
    assert world.inertia(body, 0)[1] == pytest.approx([0.3, 0.2, 0.1])


def _pybullet_importers() -> set[str]:
    out = set()
    for path in CELL.rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                     else [node.module or ""] if isinstance(node, ast.ImportFrom) else [])
            if any(n.split(".")[0] == "pybullet" for n in names):
                out.add(str(path.relative_to(CELL)))
    return out


def test_only_the_world_and_the_ik_call_pybullet():
    # ARCHITECTURE.md says so: everything else goes through World
    assert _pybullet_importers() == {"world.py", "ik.py"}


def test_station_module_imports_only_numpy_at_module_level():
    # CellLayout is a settings dataclass: the CLI builds options from it, so no scipy/pybullet
    tree = ast.parse((CELL / "station.py").read_text())
    top = {n.module if isinstance(n, ast.ImportFrom) else a.name
           for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))
           for a in (n.names if isinstance(n, ast.Import) else [n])}
    assert top <= {"__future__", "math", "os", "dataclasses", "typing", "numpy", "checks",
                   "errors"}, top
