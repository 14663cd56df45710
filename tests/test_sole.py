"""Generated soles (watertight, sizes, mirror, ground truth on the mesh edge), user meshes, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from matplotlib.path import Path as PolyPath
from scipy.spatial import cKDTree

from cell.cli import main
from cell.errors import InputError, MeshError, OutputExistsError
from cell.geometry import loop_length, signed_area
from cell.io import read_csv
from cell.sole import Sole, SoleSpec, load_sole, make_sole, plot_sole, sole_length_mm


@pytest.fixture(scope="module")
def right():
    return make_sole(SoleSpec())


def _distance_to_sharp_edges(sole: Sole, points: np.ndarray) -> np.ndarray:
    """Distance from each point to the nearest mesh edge whose faces meet at more than 45 deg."""
    mesh = trimesh.Trimesh(sole.vertices, sole.faces, process=False)
    edges = mesh.face_adjacency_edges[mesh.face_adjacency_angles > np.radians(45)]
    a, b = sole.vertices[edges[:, 0]], sole.vertices[edges[:, 1]]
    _, near = cKDTree((a + b) / 2).query(points, k=30)
    a, b = a[near], b[near]                                       # (M, 30, 3)
    ab = b - a
    t = np.clip(np.einsum("mkj,mkj->mk", points[:, None] - a, ab) / np.einsum("mkj,mkj->mk", ab, ab),
                0, 1)
    return np.linalg.norm(points[:, None] - (a + t[..., None] * ab), axis=2).min(axis=1)


def _check_loop(loop, spacing_max=1.0):
    assert loop.ndim == 2 and loop.shape[1] == 3
    assert not np.allclose(loop[0], loop[-1])                      # first point not repeated
    assert signed_area(loop) > 0                           # counter-clockwise from above
    assert loop[0, 0] == pytest.approx(loop[:, 0].min(), abs=1e-9)  # starts at the heel
    step = np.linalg.norm(np.diff(loop, axis=0, append=loop[:1]), axis=1)
    assert step.max() <= spacing_max and step.min() > 0


def _check_frames(loop, inward, normal):
    np.testing.assert_allclose(np.linalg.norm(inward, axis=1), 1, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(normal, axis=1), 1, atol=1e-9)
    assert normal[:, 2].min() > 0.5                                 # top surface, pointing up
    assert np.abs(np.sum(inward * normal, axis=1)).max() < 1e-9     # inward lies in the surface
    inside = PolyPath(loop[:, :2]).contains_points(loop[:, :2] + 1.0 * inward[:, :2])
    assert inside.all()


# -- generated soles ---------------------------------------------------------------------------
def test_default_sole_is_watertight_with_the_paper_size(right):
    mesh = trimesh.Trimesh(right.vertices, right.faces, process=False)
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0
    assert np.all(np.abs(right.extent_mm - [290, 105, 25]) <= [0.01, 1.0, 0.01])
    lo, hi = right.vertices.min(0), right.vertices.max(0)
    np.testing.assert_allclose((lo[:2] + hi[:2]) / 2, 0, atol=1e-9)  # footprint bbox centre
    assert lo[2] == pytest.approx(0, abs=1e-12)                      # bottom on z = 0


def test_rim_and_glue_path_are_closed_ccw_loops_from_the_heel(right):
    _check_loop(right.rim)
    _check_loop(right.glue_path)
    _check_frames(right.rim, right.rim_inward, right.rim_normal)
    np.testing.assert_array_equal(right.glue_path, right.rim)        # margin 0
    assert 640 < loop_length(right.rim) < 720


def test_rim_lies_on_the_mesh_edge(right):
    d = _distance_to_sharp_edges(right, right.rim)
    assert d.max() < 1e-9
    top = right.vertices[:, 2].max()
    assert right.rim[:, 2].max() == pytest.approx(top, abs=1e-9)    # it is the top edge


@pytest.mark.parametrize("size", [35, 42, 48])
def test_sizes_scale_as_asked(size):
    sole = make_sole(SoleSpec(size_eu=size))
    assert sole.extent_mm[0] == pytest.approx(sole_length_mm(size), abs=0.01)
    assert sole.extent_mm[1] == pytest.approx(105.18 * sole_length_mm(size) / 290, rel=0.01)
    assert sole_length_mm(42) == pytest.approx(290)


def test_left_is_the_mirror_of_right(right):
    left = make_sole(SoleSpec(side="left"))
    flip = np.array([1.0, -1.0, 1.0])
    np.testing.assert_allclose(left.vertices, right.vertices * flip, atol=1e-12)
    mirrored = np.vstack([right.rim[:1], right.rim[:0:-1]]) * flip  # reversed to stay CCW
    np.testing.assert_allclose(left.rim, mirrored, atol=1e-12)
    _check_loop(left.rim)
    _check_frames(left.rim, left.rim_inward, left.rim_normal)
    assert trimesh.Trimesh(left.vertices, left.faces, process=False).volume > 0


def test_glue_path_is_moved_inward_by_the_margin_on_the_surface():
    import open3d as o3d

    spec = SoleSpec(cup_height_mm=3.0, side="left")
    sole = make_sole(spec, margin_mm=4.0)
    _check_loop(sole.rim)
    _check_frames(sole.glue_path, sole.glue_inward, sole.glue_normal)
    d = np.linalg.norm(sole.glue_path - sole.rim, axis=1)
    # 4 mm along the surface: the straight chord over the curved cup edge is a little shorter.
    assert d.max() <= 4.0 + 1e-6 and d.min() > 3.8
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(sole.vertices.astype(np.float32)),
                        o3d.core.Tensor(sole.faces.astype(np.uint32)))
    on = scene.compute_distance(o3d.core.Tensor(sole.glue_path.astype(np.float32))).numpy()
    assert on.max() < 1e-3
    assert sole.rim[:, 2].min() > sole.glue_path[:, 2].min()        # the cup edge is higher


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**32 - 1))
def test_random_soles_are_valid(seed):
    spec = SoleSpec.random(np.random.default_rng(seed))
    sole = make_sole(spec, margin_mm=0.0)
    assert trimesh.Trimesh(sole.vertices, sole.faces, process=False).is_watertight
    _check_loop(sole.rim)
    _check_frames(sole.rim, sole.rim_inward, sole.rim_normal)
    assert _distance_to_sharp_edges(sole, sole.rim[::10]).max() < 1e-9
    assert sole.extent_mm[0] >= sole_length_mm(spec.size_eu) - 1e-6


def test_random_spec_is_deterministic_and_keeps_fixed_fields():
    a = SoleSpec.random(np.random.default_rng(3), size_eu=44, side="left")
    b = SoleSpec.random(np.random.default_rng(3), size_eu=44, side="left")
    assert a == b and a.size_eu == 44 and a.side == "left"
    assert SoleSpec.random(np.random.default_rng(4)) != SoleSpec.random(np.random.default_rng(5))
    with pytest.raises(InputError, match="no field"):
        SoleSpec.random(np.random.default_rng(0), colour="red")


@pytest.mark.parametrize("kwargs, match", [
    ({"size_eu": 60}, r"SoleSpec.size_eu must be in \[35, 48\], got 60"),
    ({"side": "middle"}, "SoleSpec.side must be one of 'left', 'right'; got 'middle'"),
    ({"draft_deg": float("nan")}, "draft_deg"),
    ({"bumps": ((0.5, 0.9, 1.0, 10.0),)}, r"bumps\[0\]"),
])
def test_bad_spec(kwargs, match):
    with pytest.raises(InputError, match=match):
        SoleSpec(**kwargs)


def test_bad_margin_and_impossible_draft():
    with pytest.raises(InputError, match=r"margin_mm must be in \[0, 20\], got -1"):
        make_sole(margin_mm=-1.0)
    with pytest.raises(MeshError, match="folded top surface: the draft moves the top outline by "
                                        "up to 43.7 mm"):
        make_sole(SoleSpec(size_eu=35, draft_deg=20, forefoot_mm=60, heel_rise_mm=60))


# -- saving, plotting, user meshes ------------------------------------------------------------
def test_save_and_load_round_trip(right, tmp_path):
    paths = right.save(tmp_path)
    assert {p.name for p in paths.values()} == {"sole.stl", "rim.csv", "glue_path.csv",
                                               "sole.json"}
    cols = read_csv(tmp_path / "rim.csv", ["x_mm", "y_mm", "z_mm", "nx", "ix"])
    np.testing.assert_allclose(cols["x_mm"], right.rim[:, 0], atol=1e-6)
    loaded = load_sole(tmp_path / "sole.stl", rim=tmp_path / "rim.csv")
    np.testing.assert_allclose(loaded.origin_mm, 0, atol=1e-4)
    assert len(loaded.faces) == len(right.faces)
    np.testing.assert_allclose(loaded.rim, right.rim, atol=1e-4)
    assert np.sum(loaded.rim_normal * right.rim_normal, axis=1).min() > 0.99
    assert np.sum(loaded.rim_inward * right.rim_inward, axis=1).min() > 0.99
    assert json.loads((tmp_path / "sole.json").read_text())["spec"]["size_eu"] == 42


def test_save_never_overwrites_and_writes_nothing_on_conflict(right, tmp_path):
    (tmp_path / "rim.csv").write_text("mine\n")
    with pytest.raises(OutputExistsError, match="rim.csv exists already"):
        right.save(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["rim.csv"]
    assert (tmp_path / "rim.csv").read_text() == "mine\n"
    right.save(tmp_path, force=True)
    assert (tmp_path / "sole.stl").stat().st_size > 1000


def test_plot_sole(right, tmp_path):
    path = plot_sole(right, tmp_path / "sole.png")
    assert path.stat().st_size > 10_000


def test_load_user_mesh_moves_it_into_the_sole_frame(tmp_path):
    box = trimesh.creation.box((200.0, 80.0, 20.0))
    box.apply_translation((100.0, -50.0, 40.0))
    box.export(tmp_path / "box.obj")
    sole = load_sole(tmp_path / "box.obj")
    np.testing.assert_allclose(sole.origin_mm, [100, -50, 30], atol=1e-9)
    np.testing.assert_allclose(sole.vertices.min(0), [-100, -40, 0], atol=1e-9)
    # no rim given: the mesh's own top edge, the box's top rectangle (z = 20 mm, 200 x 80 mm)
    assert sole.rim_source == "mesh" and sole.has_ground_truth
    np.testing.assert_allclose(sole.rim[:, 2], 20.0, atol=1e-9)
    np.testing.assert_allclose(np.ptp(sole.rim[:, :2], axis=0), [200, 80], atol=1e-9)
    inverted = trimesh.Trimesh(box.vertices, box.faces[:, ::-1], process=False)
    inverted.export(tmp_path / "inverted.ply")
    fixed = load_sole(tmp_path / "inverted.ply")
    assert trimesh.Trimesh(fixed.vertices, fixed.faces, process=False).volume > 0


def test_bad_user_meshes(tmp_path):
    trimesh.creation.box((0.29, 0.1, 0.025)).export(tmp_path / "metres.stl")
    with pytest.raises(MeshError, match="under 1 mm: the mesh looks like it is in metres"):
        load_sole(tmp_path / "metres.stl")
    trimesh.creation.box((3000.0, 100.0, 20.0)).export(tmp_path / "huge.stl")
    with pytest.raises(MeshError, match="over 2 m"):
        load_sole(tmp_path / "huge.stl")
    box = trimesh.creation.box((200.0, 80.0, 20.0))
    trimesh.Trimesh(box.vertices, box.faces[:-1]).export(tmp_path / "open.stl")
    with pytest.raises(MeshError, match="not watertight"):
        load_sole(tmp_path / "open.stl")
    (tmp_path / "empty.stl").write_bytes(b"")
    with pytest.raises(MeshError, match="empty.stl"):
        load_sole(tmp_path / "empty.stl")
    with pytest.raises(MeshError, match="missing.stl: no such mesh file"):
        load_sole(tmp_path / "missing.stl")
    (tmp_path / "sole.step").write_text("ISO-10303-21;\n")
    with pytest.raises(MeshError, match="unsupported mesh format '.step'"):
        load_sole(tmp_path / "sole.step")
    box.export(tmp_path / "box.stl")
    far = np.column_stack([np.cos(np.linspace(0, 6, 50)), np.sin(np.linspace(0, 6, 50)),
                           np.full(50, 50.0)]) * [90, 30, 1]
    with pytest.raises(MeshError, match="is not on the mesh's top edge"):
        load_sole(tmp_path / "box.stl", rim=far)


# -- CLI --------------------------------------------------------------------------------------------
def test_cli_sole(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["sole", "--size", "40", "--side", "left", "--seed", "0", "-o", str(out)]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert names == ["glue_path.csv", "rim.csv", "sole.json", "sole.png", "sole.stl"]
    spec = json.loads((out / "sole.json").read_text())["spec"]
    assert spec["size_eu"] == 40 and spec["side"] == "left"
    assert (out / "rim.csv").read_text().startswith("x_mm,y_mm,z_mm,")
    capsys.readouterr()
    assert main(["sole", "--size", "40", "-o", str(out)]) == 2
    assert "exists already" in capsys.readouterr().err
    assert main(["sole", "--size", "40", "--format", "ply", "-o", str(out), "--force"]) == 0
    assert (out / "sole.ply").is_file()
    assert main(["sole", "--size", "30", "-o", str(tmp_path / "bad")]) == 2
    assert "SoleSpec.size_eu must be in [35, 48], got 30" in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_cup_height_from_the_bounded_rim_distance_is_the_full_ones():
    """The cup edge needs the distance to the rim only within its width: the bounded search
    make_sole uses gives the same heights as the full distance, to the last bit."""
    from cell.sole import _Heights, _outline

    spec = SoleSpec(cup_height_mm=3.0, cup_width_mm=6.0)
    outline = _outline(spec)
    heights = _Heights(spec, float(outline[0, 0]), float(np.ptp(outline[:, 1])), outline)
    rng = np.random.default_rng(3)
    xy = outline[rng.integers(0, len(outline), 4000)] + rng.normal(0, 8.0, (4000, 2))
    full = heights.rim_tree.query(xy)[0]
    assert (full < 6.0).mean() > 0.3 and (full > 6.0).mean() > 0.3  # both sides of the width
    np.testing.assert_array_equal(heights.top(xy[:, 0], xy[:, 1]),
                                  heights.top(xy[:, 0], xy[:, 1], dist=full))
