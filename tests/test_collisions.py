"""Collisions before execution: surface points of a part, signed distances to the arm's shapes,
clearances to bodies, the part and the arm itself, what may touch, and the check of a path."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st

from cell.arm import load_arm
from cell.collisions import (
    Clearances,
    CollisionCheck,
    _sdf,
    _Shape,
    _urdf_shapes,
    check_path,
    surface_points,
)
from cell.errors import CollisionError, InputError

# A 6-joint test arm of boxes: a 300 mm column (j0 turns it), a 200 mm upper arm (j1) and a
# 250 mm forearm (j2) that can fold back onto the column, and a small wrist (j3-j5) whose last
# link, "tool", is a 20 x 20 x 50 mm box 50 mm beyond the wrist; straight up, the tool's far
# face (the TCP) is 900 mm above the stand.
_LINK = ('<link name="{name}"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" ixz="0" '
         'iyy="0.01" iyz="0" izz="0.01"/></inertial>{geom}</link>')
_BOX = '<collision><origin xyz="{x} {y} {z}"/><geometry><box size="{sx} {sy} {sz}"/></geometry></collision>'
_JOINT = ('<joint name="{name}" type="revolute"><parent link="{p}"/><child link="{c}"/>'
          '<origin xyz="0 0 {z}"/><axis xyz="{axis}"/><limit lower="-3.1" upper="3.1" '
          'effort="100" velocity="2"/></joint>')


def _arm_urdf(tmp_path):
    links = [("base", _BOX.format(x=0, y=0, z=0.025, sx=0.1, sy=0.1, sz=0.05)),
             ("column", _BOX.format(x=0, y=0, z=0.15, sx=0.06, sy=0.06, sz=0.3)),
             ("upper", _BOX.format(x=0, y=0.05, z=0.1, sx=0.04, sy=0.04, sz=0.2)),
             ("fore", _BOX.format(x=0, y=0, z=0.125, sx=0.04, sy=0.04, sz=0.25)),
             ("w1", ""), ("w2", ""),
             ("tool", _BOX.format(x=0, y=0, z=0.075, sx=0.02, sy=0.02, sz=0.05))]
    joints = [("j0", "base", "column", 0.05, "0 0 1"), ("j1", "column", "upper", 0.3, "0 1 0"),
              ("j2", "upper", "fore", 0.2, "0 1 0"), ("j3", "fore", "w1", 0.25, "0 0 1"),
              ("j4", "w1", "w2", 0.0, "0 1 0"), ("j5", "w2", "tool", 0.0, "0 0 1")]
    body = "".join(_LINK.format(name=n, geom=g) for n, g in links)
    body += "".join(_JOINT.format(name=n, p=p, c=c, z=z, axis=a) for n, p, c, z, a in joints)
    path = tmp_path / "boxes.urdf"
    path.write_text(f'<robot name="boxes">{body}</robot>')
    return path


@pytest.fixture
def arm(world, tmp_path):
    """The box arm on a 200 mm stand whose top is at z = 0, TCP at the tool's bottom face."""
    stand = world.add_box((200.0, 200.0, 200.0), (0.0, 0.0, -100.0))
    a = load_arm(world, _arm_urdf(tmp_path), "tool", tcp_offset_mm=(0.0, 0.0, 100.0))
    return world, a, stand


def _plane(z, half=150.0, spacing=0.5, centre=(0.0, 0.0)):
    g = np.arange(-half, half + 1e-9, spacing)
    x, y = np.meshgrid(g + centre[0], g + centre[1])
    return np.column_stack([x.ravel(), y.ravel(), np.full(x.size, z)])


# -- points on a part -------------------------------------------------------------------------
@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**31), spacing=st.sampled_from([0.5, 1.0, 2.0]))
def test_every_point_of_a_face_is_within_the_spacing_of_a_surface_point(seed, spacing):
    rng = np.random.default_rng(seed)
    tri = rng.uniform(-40, 40, (3, 3)) * [1, 1, 0.2]
    if np.cross(tri[1] - tri[0], tri[2] - tri[0])[2] < 0:
        tri = tri[[0, 2, 1]]  # face up
    from scipy.spatial import cKDTree

    pts = surface_points(tri, [[0, 1, 2]], spacing)
    probe = rng.dirichlet(np.ones(3), 2000) @ tri
    nearest = cKDTree(pts).query(probe)[0]
    # rows and columns a spacing apart, thinned to a point per half-spacing cube
    assert nearest.max() <= 1.25 * spacing  # measured on the default sole: 0.76 x the spacing
    assert np.array_equal(pts, surface_points(tri, [[0, 1, 2]], spacing))


def test_faces_turned_to_the_belt_get_no_points():
    box = trimesh.creation.box(extents=(100.0, 60.0, 20.0))  # z from -10 to 10
    pts = surface_points(box.vertices, box.faces, 1.0)
    bottom = np.isclose(pts[:, 2], -10.0)
    inside = bottom & (np.abs(pts[:, 0]) < 49) & (np.abs(pts[:, 1]) < 29)
    assert not inside.any() and np.isclose(pts[:, 2], 10.0).sum() > 5000  # the top is covered


# -- signed distances to the arm's shapes -----------------------------------------------------
@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**31))
def test_shape_distances_match_the_meshes(seed):
    rng = np.random.default_rng(seed)
    p = rng.uniform(-60, 60, (200, 3))
    cases = [(_Shape("l", np.eye(4), "box", np.array([20.0, 10.0, 30.0]), None, np.zeros(3), 1.0,
                     np.zeros(3)), trimesh.creation.box(extents=(40.0, 20.0, 60.0))),
             (_Shape("l", np.eye(4), "sphere", np.array([25.0]), None, np.zeros(3), 1.0,
                     np.zeros(3)), trimesh.creation.icosphere(subdivisions=4, radius=25.0)),
             (_Shape("l", np.eye(4), "cylinder", np.array([15.0, 25.0]), None, np.zeros(3), 1.0,
                     np.zeros(3)), trimesh.creation.cylinder(radius=15.0, height=50.0, sections=128))]
    for shape, mesh in cases:
        want = -trimesh.proximity.signed_distance(mesh, p)  # trimesh: positive inside
        # the meshes are polygons: 0.04 mm off the sphere, 0.005 mm off the cylinder
        np.testing.assert_allclose(_sdf(shape, p), want, atol=0.05, err_msg=shape.kind)
    # a convex hull: exact inside, a lower bound outside
    from scipy.spatial import ConvexHull

    box = trimesh.creation.box(extents=(40.0, 20.0, 60.0))
    hull = _Shape("l", np.eye(4), "hull", np.zeros(0), ConvexHull(box.vertices).equations,
                  np.zeros(3), 1.0, np.zeros(3))
    want = -trimesh.proximity.signed_distance(box, p)
    got = _sdf(hull, p)
    np.testing.assert_allclose(got[want < 0], want[want < 0], atol=1e-9)
    assert np.all(got <= want + 1e-9)


def test_urdf_shapes_are_the_collision_elements():
    import pybullet_data

    kinds = sorted({s.kind for s in _urdf_shapes(f"{pybullet_data.getDataPath()}/xarm/"
                                                 "xarm6_robot.urdf")})
    assert kinds == ["hull"]  # meshes: one hull per OBJ object (VHACD's convex pieces)
    assert len(_urdf_shapes(f"{pybullet_data.getDataPath()}/xarm/xarm6_robot.urdf")) == 21


# -- clearances -------------------------------------------------------------------------------
def test_a_part_below_the_tool_is_measured_and_the_tip_may_touch(arm, tmp_path):
    world, a, stand = arm
    q = np.zeros(6)  # straight up: the tool's far face (the TCP) 900 mm up
    a.set_joints(q)
    top = a.tcp()[0][2]
    assert top == pytest.approx(900.0, abs=1e-3)
    part = _plane(top + 3.0, half=60.0, centre=a.tcp()[0][:2])  # 3 mm beyond the tool
    scene = Clearances(a, {"stand": stand}, parts={"part": part}, mount="stand",
                       settings=CollisionCheck(tip_allowance_mm=0.0))
    found = scene.at(q)
    assert found["part"][0] == pytest.approx(3.0, abs=1e-6)
    assert scene.names[found["part"][1]] == "tool" and "stand" not in found  # base on its mount
    # with the default 10 mm tip allowance, what lies under the tool's corners still counts,
    # the patch right under the tip does not: the nozzle may touch the part there
    tip = Clearances(a, {"stand": stand}, parts={"part": part}, mount="stand")
    assert tip.at(q)["part"][0] == pytest.approx(3.0, abs=1e-6)
    patch = part[np.linalg.norm(part[:, :2] - a.tcp()[0][:2], axis=1) < 8.0]
    tip = Clearances(a, {"stand": stand}, parts={"part": patch}, mount="stand")
    assert "part" not in tip.at(q)
    with pytest.raises(InputError, match="mount 'table' is not among the bodies"):
        Clearances(a, {"stand": stand}, mount="table")


def test_a_path_into_an_obstacle_stops_naming_link_body_and_sample(arm):
    world, a, stand = arm
    box = world.add_box((100.0, 100.0, 100.0), (-300.0, 0.0, 450.0))
    scene = Clearances(a, {"stand": stand, "fixture": box}, mount="stand")
    # j1 leans the arm over toward -x, into the box
    path = np.zeros((400, 6))
    path[:, 1] = np.linspace(0.0, -1.2, 400)
    with pytest.raises(CollisionError, match=r"sample (\d+): link \w+ collides with the fixture "
                                             r"\((\d+\.\d) mm deep\)") as exc:
        check_path(scene, path)
    err = exc.value
    assert err.body == "fixture" and err.distance_mm < 0 and 0 < err.index < 400
    assert err.link in ("upper", "fore", "tool")
    # stopped just short of it: a warning, with where
    ok = check_path(scene, path[: max(err.index - 60, 1)])
    assert ok.min_mm["stand"] is None and (ok.min_mm["fixture"] is None
                                           or ok.min_mm["fixture"] > 0)


def test_clearances_under_the_warning_distance_are_warnings(arm):
    world, a, stand = arm
    a.set_joints(np.zeros(6))
    lo, hi = world.aabb(a.body, a.tool_index)  # the tool, straight up, 20 mm wide
    centre = (lo + hi) / 2
    box = world.add_box((50.0, 50.0, 50.0), centre + [10.0 + 60.0 + 25.0, 0.0, 0.0])  # 60 mm off
    scene = Clearances(a, {"stand": stand, "fixture": box}, mount="stand",
                       settings=CollisionCheck(warn_clearance_mm=80.0))
    result = check_path(scene, np.zeros((3, 6)))
    assert result.min_mm["fixture"] == pytest.approx(60.0, abs=1.5)
    (line,) = result.warnings()
    assert line.startswith("clearance: link tool passes 60") and "from the fixture" in line
    assert result.to_dict()["min_clearance_mm"]["fixture"]["link"] == "tool"


def test_the_arm_folding_onto_itself_is_a_self_collision(arm):
    world, a, stand = arm
    scene = Clearances(a, {"stand": stand}, mount="stand")
    assert scene.at(np.zeros(6)) == {}  # stretched up: nothing near
    folded = np.array([0.0, 0.0, 3.0, 0.0, 0.0, 0.0])  # the forearm comes down past the column
    path = np.linspace(np.zeros(6), folded, 200)
    with pytest.raises(CollisionError, match=r"sample \d+: link column collides with link fore "
                                             r"of the arm") as exc:
        check_path(scene, path)
    assert exc.value.body == "self" and exc.value.link == "column / fore"
    assert 150 < exc.value.index < 200  # where the fold brings them together


def test_checked_samples_are_no_more_than_a_step_of_motion_apart(arm):
    world, a, stand = arm
    scene = Clearances(a, {"stand": stand}, mount="stand", settings=CollisionCheck(step_mm=4.0))
    path = np.zeros((3000, 6))
    path[:, 0] = np.linspace(0.0, 1.0, 3000)  # the whole arm turns 1 rad about the column
    picks = scene.samples_to_check(path)
    assert picks[0] == 0 and picks[-1] == 2999
    tips = []
    for q in path[picks]:
        a.set_joints(q)
        tips.append(a.tcp()[0])
    assert np.linalg.norm(np.diff(tips, axis=0), axis=1).max() <= 4.0
    assert len(picks) < 3000 / 5  # and not every sample
