"""The laser-line scanner: known solids, shadows, noise, stitching, casters, soles, files, CLI."""

from __future__ import annotations

import json
import math
from dataclasses import replace

import numpy as np
import pybullet as pb
import pytest
import trimesh
from scipy.spatial import cKDTree

from cell.cli import main
from cell.conveyor import ConveyorConfig, SolePose
from cell.errors import InputError, LimitError, MeshError, OutputExistsError, ScanError
from cell.io import read_point_cloud
from cell.scanner import ScannerConfig, plot_scan, scan
from cell.sole import Sole, SoleSpec, load_sole, make_sole

COARSE = ScannerConfig(spacing_mm=0.5)           # 641 rays per profile, 0.2 mm line spacing


def _solid(mesh: trimesh.Trimesh) -> Sole:
    """A trimesh solid as a Sole: footprint centred, bottom on z = 0, no ground truth."""
    v = mesh.vertices - np.r_[(mesh.bounds[0, :2] + mesh.bounds[1, :2]) / 2, mesh.bounds[0, 2]]
    return Sole(v, mesh.faces)


def _wedge(length=120.0, width=60.0, z0=10.0, z1=40.0) -> Sole:
    """A box whose top is the tilted plane z = z0 .. z1 from x = -length/2 to +length/2."""
    box = trimesh.creation.box((length, width, 1.0))
    v = box.vertices.copy()
    top = v[:, 2] > 0
    v[~top, 2] = 0.0
    v[top, 2] = z0 + (v[top, 0] + length / 2) / length * (z1 - z0)
    return Sole(v, box.faces)


def _plane_distance(points, length=120.0, z0=10.0, z1=40.0):
    slope = (z1 - z0) / length
    return (points[:, 2] - z0 - slope * (points[:, 0] + length / 2)) / math.hypot(1.0, slope)


def _mesh_distance(sole: Sole, points: np.ndarray) -> np.ndarray:
    import open3d as o3d

    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(sole.vertices.astype(np.float32)),
                        o3d.core.Tensor(sole.faces.astype(np.uint32)))
    return scene.compute_distance(o3d.core.Tensor(points.astype(np.float32))).numpy()


def _rng(seed=0):
    return np.random.default_rng(seed)


# -- known solids -----------------------------------------------------------------------------
def test_slab_points_on_the_surface_and_line_spacing():
    slab = _solid(trimesh.creation.box((120.0, 60.0, 20.0)))
    s = scan(slab, scanner=COARSE.ideal(), rng=_rng())
    np.testing.assert_allclose(np.diff(s.profile_encoder_mm), 100.0 / 500.0, rtol=0, atol=1e-9)
    assert s.line_spacing_mm == pytest.approx(0.2)
    np.testing.assert_allclose(s.points_belt[:, 0], -s.encoder_mm, atol=0)  # stitched exactly
    on = s.points_sole[s.on_sole]
    assert _mesh_distance(slab, on).max() < 0.01
    top = on[on[:, 2] > 19.99]
    np.testing.assert_allclose(top[:, 2], 20.0, atol=1e-4)      # open3d's float32 ray distance
    # The top is covered edge to edge, to within one line / one ray spacing.
    assert top[:, 0].min() <= -60 + 0.2 + 1e-6 and top[:, 0].max() >= 60 - 0.2 - 1e-6
    assert top[:, 1].min() < -30 + 0.5 and top[:, 1].max() > 30 - 0.5
    belt = s.points_sole[~s.on_sole]
    np.testing.assert_allclose(belt[:, 2], 0.0, atol=1e-4)
    assert len(np.unique(s.profile)) == len(s.profile_encoder_mm)


def test_a_tall_box_casts_laser_and_camera_shadows():
    box = _solid(trimesh.creation.box((40.0, 40.0, 60.0)))
    cfg = ScannerConfig(spacing_mm=0.25, rate_hz=1000.0, margin_mm=40.0).ideal()  # 0.1 mm lines
    s = scan(box, scanner=cfg, rng=_rng())
    belt = s.points_sole[~s.on_sole]
    x, y = belt[:, 0], belt[:, 1]

    def count(x0, x1, y0, y1):
        return int(np.sum((x > x0) & (x < x1) & (y > y0) & (y < y1)))

    # Camera upstream at 60 deg elevation (tan = 400/231): the belt within 60/tan = 34.6 mm
    # downstream of the box is hidden from it, beyond that it is seen.
    reach = 60.0 * cfg.baseline_mm / cfg.stand_off_mm
    assert count(20.5, 20 + reach - 1.0, -10, 10) == 0
    assert count(20 + reach + 1.0, 20 + reach + 10, -10, 10) > 1000
    assert count(-30, -20.5, -10, 10) > 1000                         # upstream side: seen
    # Laser from straight above the centre: the top edge at y = 20, z = 60 hides the belt out to
    # y = 20 / (1 - 60 / 400) = 23.5 mm.
    assert count(-15, 15, 20.3, 23.3) == 0
    assert count(-15, 15, 23.8, 30) > 1000
    # Vertical walls: the ends are parallel to the laser plane, the sides face away from it.
    assert not np.any(s.on_sole & (s.points_sole[:, 2] < 59.99))


def test_drafted_walls_facing_the_camera_are_measured_the_others_not():
    frustum = trimesh.creation.box((40.0, 40.0, 60.0))
    v = frustum.vertices.copy()
    tan = math.tan(math.radians(12))                              # 12 deg draft all round
    v[v[:, 2] < 0, :2] *= 1 + 60 * tan / 20
    solid = _solid(trimesh.Trimesh(v, frustum.faces))
    s = scan(solid, scanner=COARSE.ideal(), rng=_rng())
    p = s.points_sole[s.on_sole & (s.points_sole[:, 2] < 59.9)]
    assert _mesh_distance(solid, p).max() < 0.01
    half = 20 + (60 - p[:, 2]) * tan                              # wall offset at each height
    inner = np.abs(p) < half[:, None] - 0.5                       # away from the wall corners
    upstream = (np.abs(p[:, 0] + half) < 0.01) & inner[:, 1]
    downstream = (np.abs(p[:, 0] - half) < 0.01) & inner[:, 1]
    sides = (np.abs(np.abs(p[:, 1]) - half) < 0.01) & inner[:, 0]
    # Laser incidence 78 deg < 85: the wall facing the camera is seen all the way up; the one
    # facing away is not; the sides face the laser and the camera, at grazing laser incidence.
    assert upstream.sum() > 2000 and np.ptp(p[upstream, 2]) > 55
    assert downstream.sum() == 0
    assert sides.sum() > 2000


def test_tilted_plane_distances_without_and_with_noise():
    wedge = _wedge()
    ideal = scan(wedge, scanner=COARSE.ideal(), rng=_rng())
    top = ideal.points_sole[ideal.on_sole & (np.abs(ideal.points_sole[:, 0]) < 59)
                            & (np.abs(ideal.points_sole[:, 1]) < 29)]
    assert len(top) > 30_000
    assert np.abs(_plane_distance(top)).max() < 1e-4
    noisy_cfg = ScannerConfig(spacing_mm=0.5, noise_mm=0.05, dropout=0.0, quantisation_mm=0.0)
    noisy = scan(wedge, scanner=noisy_cfg, rng=_rng())
    top = noisy.points_sole[noisy.on_sole & (np.abs(noisy.points_sole[:, 0]) < 59)
                            & (np.abs(noisy.points_sole[:, 1]) < 29)]
    # The noise is along the (nearly vertical) laser ray: off the plane by sigma * cos(tilt).
    rms = np.sqrt(np.mean(_plane_distance(top) ** 2))
    assert rms == pytest.approx(0.05 * math.cos(math.atan(30 / 120)), rel=0.05)


def test_stitching_with_belt_jitter_and_with_or_without_the_encoder():
    wedge = _wedge()
    cfg = COARSE.ideal()

    def plane_error(s):
        top = s.points_sole[s.on_sole & (np.abs(s.points_sole[:, 0]) < 55)
                            & (np.abs(s.points_sole[:, 1]) < 29)]
        return np.abs(_plane_distance(top)).max()

    comp = scan(wedge, scanner=replace(cfg, belt_jitter=True), rng=_rng(3))
    steps = np.diff(comp.profile_encoder_mm)
    assert steps.std() > 0.002 and steps.mean() == pytest.approx(0.2, rel=0.05)
    np.testing.assert_allclose(comp.profile_encoder_mm, comp.profile_travel_mm)
    assert plane_error(comp) < 1e-4                                # the encoder compensates
    raw = scan(wedge, scanner=replace(cfg, belt_jitter=True,
                                              encoder_compensation=False), rng=_rng(3))
    np.testing.assert_allclose(np.diff(raw.profile_encoder_mm), 0.2, atol=1e-9)
    assert plane_error(raw) > 0.1                                  # profiles land misplaced


def test_quantisation_and_dropouts():
    slab = _solid(trimesh.creation.box((60.0, 40.0, 20.0)))
    base = ScannerConfig(spacing_mm=0.5, noise_mm=0.05, dropout=0.0, quantisation_mm=0.0)
    full = scan(slab, scanner=base, rng=_rng())
    q = scan(slab, scanner=replace(base, quantisation_mm=0.02), rng=_rng())
    z = q.points_belt[:, 2] / 0.02
    np.testing.assert_allclose(z, np.round(z), atol=1e-6)
    d = scan(slab, scanner=replace(base, dropout=0.2), rng=_rng())
    assert len(d.points_belt) / len(full.points_belt) == pytest.approx(0.8, abs=0.01)
    lines = scan(slab, scanner=replace(base, line_dropout=0.3), rng=_rng())
    kept = len(np.unique(lines.profile)) / len(lines.profile_encoder_mm)
    assert kept == pytest.approx(0.7, abs=0.05)


def test_deterministic_for_a_seed():
    slab = _solid(trimesh.creation.box((60.0, 40.0, 20.0)))
    cfg = ScannerConfig(spacing_mm=0.5, belt_jitter=True, line_dropout=0.05)
    a, b = (scan(slab, scanner=cfg, rng=_rng(9)) for _ in range(2))
    np.testing.assert_array_equal(a.points_belt, b.points_belt)
    np.testing.assert_array_equal(a.profile, b.profile)
    c = scan(slab, scanner=cfg, rng=_rng(10))
    assert len(c.points_belt) != len(a.points_belt) or not np.array_equal(c.points_belt,
                                                                          a.points_belt)


@pytest.mark.regression
@pytest.mark.parametrize("threads", [1, 2])
def test_a_seeded_scan_gives_the_pinned_cloud(threads):
    """Golden values (they mirror the implementation; an open3d upgrade may move them). Regenerate:
    print the same quantities from the scan below and paste them. Pinned from the numpy
    implementation before the compiled kernels (it gave the same cloud to the last bit): six
    chunks of draws, every error source on. 1e-4 mm leaves room for open3d's float32 ray distance
    on another CPU (an ulp is 3e-5 mm at 400 mm); noise (50 um) and quantisation (10 um) are far
    above it. One flipped shadow or incidence test shifts every later draw."""
    cfg = ScannerConfig(spacing_mm=0.5, rate_hz=100.0, dropout=0.05, line_dropout=0.1,
                        belt_jitter=True, threads=threads)
    s = scan(make_sole(), scanner=cfg, pose=SolePose(4.0, -6.0, 20.0), rng=_rng(7))
    assert (len(s.points_belt), int(s.on_sole.sum()), len(s.profile_encoder_mm),
            s.rays_cast) == (152818, 38370, 292, 244975)
    idx = [2899, 30150, 51933, 77287, 111374, 148208]
    assert s.on_sole[idx].all()
    np.testing.assert_allclose(s.points_belt[idx], [
        [138.8241813, 26.8257653, 16.77], [84.8396415, 52.4391788, 11.56],
        [45.9301080, 25.3502257, 10.0], [-0.6182762, -4.8456090, 12.35],
        [-57.7759556, -62.5618024, 23.69], [-129.7612546, -37.3678887, 1.41]], rtol=0, atol=1e-4)
    np.testing.assert_array_equal(s.profile[idx], [6, 59, 98, 145, 206, 283])
    np.testing.assert_allclose(s.points_belt.mean(0), [2.2367467, 0.2430964, 3.8063651],
                               rtol=0, atol=1e-6)
    np.testing.assert_allclose(s.points_sole[s.on_sole].mean(0),
                               [10.7001749, -3.1336075, 15.1598100], rtol=0, atol=1e-6)
    np.testing.assert_array_equal(s.points_sole, s.pose.to_sole(s.points_belt))  # bit for bit
    np.testing.assert_array_equal(s.points_belt[:, 0], -s.encoder_mm)


def test_pybullet_and_open3d_casters_agree():
    sole = make_sole(SoleSpec(size_eu=38, cup_height_mm=2.0))
    pose = SolePose(5.0, -10.0, 20.0)
    cfg = ScannerConfig(spacing_mm=1.0, rate_hz=100.0).ideal()      # 1 mm x 1 mm
    o3d_scan = scan(sole, scanner=cfg, pose=pose, rng=_rng())
    pb_scan = scan(sole, scanner=replace(cfg, caster="pybullet"),
                   pose=pose, rng=_rng())
    assert abs(len(pb_scan.points_belt) - len(o3d_scan.points_belt)) <= 2e-4 * len(
        o3d_scan.points_belt)
    d1, _ = cKDTree(o3d_scan.points_belt).query(pb_scan.points_belt)
    d2, _ = cKDTree(pb_scan.points_belt).query(o3d_scan.points_belt)
    assert np.quantile(d1, 0.999) < 1e-3 and np.quantile(d2, 0.999) < 1e-3
    assert pb_scan.on_sole.sum() == pytest.approx(o3d_scan.on_sole.sum(), rel=2e-4)


# -- generated soles ----------------------------------------------------------------------------
def test_noise_free_scan_of_a_sole_lies_on_its_mesh():
    sole = make_sole(SoleSpec(side="left", cup_height_mm=3.0,
                              bumps=((0.3, 0.1, 0.8, 12.0), (0.7, -0.2, 0.5, 9.0))))
    s = scan(sole, scanner=ScannerConfig(spacing_mm=0.5, rate_hz=250.0).ideal(),
             pose=SolePose(-8.0, 12.0, -25.0), rng=_rng())
    d = _mesh_distance(sole, s.points_sole[s.on_sole])
    assert s.on_sole.sum() > 50_000 and d.max() < 0.01


@pytest.mark.parametrize("pose, spec", [
    (SolePose(), SoleSpec()),
    (SolePose(10.0, 20.0, 30.0), SoleSpec()),
    (SolePose(-10.0, -20.0, -30.0), SoleSpec(size_eu=47, side="left", cup_height_mm=3.0)),
])
def test_default_scan_noise_and_rim_coverage(pose, spec):
    """Full default scan (~1300 rays x ~1500 profiles): RMS = sigma, the rim region covered."""
    sole = make_sole(spec)
    s = scan(sole, pose=pose, rng=_rng(1))
    assert 1200 < len(s.profile_encoder_mm) < 1800 and s.scanner.n_rays == 1281
    pts = s.points_sole[s.on_sole]
    rms = np.sqrt(np.mean(_mesh_distance(sole, pts) ** 2))
    assert rms == pytest.approx(0.05, rel=0.08)
    # Along the true rim, every stretch has a scanned point within 0.5 mm: no gap > 2 mm.
    near, _ = cKDTree(pts).query(sole.rim)
    uncovered = np.r_[near > 0.5, near > 0.5]
    run = longest = 0
    for u in uncovered:
        run = run + 1 if u else 0
        longest = max(longest, run)
    assert min(longest, len(sole.rim)) * 0.5 <= 2.0


def test_user_mesh_points_come_back_in_its_own_coordinates(tmp_path):
    box = trimesh.creation.box((150.0, 60.0, 20.0))
    box.apply_translation((500.0, 300.0, 110.0))                 # a mesh far from the origin
    box.export(tmp_path / "part.stl")
    sole = load_sole(tmp_path / "part.stl")
    s = scan(sole, scanner=COARSE.ideal(), rng=_rng())
    top = s.points("sole")[s.on_sole & (s.points_sole[:, 2] > 19.99)]
    np.testing.assert_allclose(top[:, 2], 120.0, atol=1e-4)
    assert np.abs(top[:, 0].mean() - 500.0) < 1.0 and np.abs(top[:, 1].mean() - 300.0) < 1.0


# -- world, files, errors ------------------------------------------------------------------------
def test_scan_in_a_given_world_leaves_the_belt_and_sole_there(world):
    slab = _solid(trimesh.creation.box((60.0, 40.0, 20.0)))
    s = scan(slab, scanner=ScannerConfig(spacing_mm=1.0, rate_hz=100.0), rng=_rng(), world=world)
    assert pb.getNumBodies(physicsClientId=world.client) == 2
    pos, _ = world.pose(1)
    assert pos[0] == pytest.approx(s.profile_travel_mm[-1])      # the sole has passed the laser
    assert pos[0] > 30.0


def test_save_writes_ply_and_json_and_never_overwrites(tmp_path):
    slab = _solid(trimesh.creation.box((60.0, 40.0, 20.0)))
    s = scan(slab, scanner=ScannerConfig(spacing_mm=1.0, rate_hz=100.0), pose=SolePose(0, 5, 10),
             rng=_rng())
    ply, side = s.save(tmp_path / "cloud.ply", frame="belt", extra={"seed": 0})
    np.testing.assert_allclose(read_point_cloud(ply), s.points_belt, atol=1e-9)
    meta = json.loads(side.read_text())
    assert meta["frame"] == "belt" and meta["seed"] == 0 and meta["pose"]["yaw_deg"] == 10
    assert meta["points"] == len(s.points_belt) and meta["scanner"]["noise_mm"] == 0.05
    side.unlink()
    with pytest.raises(OutputExistsError, match="cloud.ply exists already"):
        s.save(tmp_path / "cloud.ply")
    assert not side.exists()                                      # nothing half-written
    s.save(tmp_path / "cloud.ply", force=True)
    np.testing.assert_allclose(read_point_cloud(ply), s.points_sole, atol=1e-9)
    assert plot_scan(s, tmp_path / "cloud.png", sole=slab).stat().st_size > 5000


def test_bad_input():
    slab = _solid(trimesh.creation.box((60.0, 40.0, 20.0)))
    with pytest.raises(ScanError, match=r"outside the scanner's field of \+-160 mm"):
        scan(slab, pose=SolePose(y_mm=150.0), rng=_rng())
    with pytest.raises(MeshError, match="larger than the belt"):
        scan(_solid(trimesh.creation.box((60.0, 450.0, 20.0))), rng=_rng())
    with pytest.raises(LimitError, match="rate_hz must be > 0, got 0"):
        ScannerConfig(rate_hz=0)
    with pytest.raises(LimitError, match="rate_hz must be > 0, got -500"):
        ScannerConfig(rate_hz=-500)
    with pytest.raises(LimitError, match="speed_mm_s must be > 0"):
        scan(slab, conveyor=ConveyorConfig(speed_mm_s=0.0), rng=_rng())
    with pytest.raises(InputError, match="caster must be one of open3d, pybullet"):
        ScannerConfig(caster="embree")
    with pytest.raises(InputError, match="rng must be a numpy.random.Generator"):
        scan(slab, rng=0)
    with pytest.raises(LimitError, match="100000"):
        ScannerConfig(spacing_mm=0.001)


# -- CLI ---------------------------------------------------------------------------------------------
def test_cli_scan(tmp_path, capsys):
    out = tmp_path / "cloud.ply"
    fast = ["--spacing", "1", "--rate", "100"]
    assert main(["scan", "--size", "40", "--side", "left", "-o", str(out), "--yaw", "15",
                 "--plot", *fast]) == 0
    meta = json.loads(out.with_suffix(".json").read_text())
    assert meta["pose"]["yaw_deg"] == 15 and meta["seed"] == 0 and meta["frame"] == "sole"
    assert meta["sole_spec"]["size_eu"] == 40 and out.with_suffix(".png").is_file()
    assert len(read_point_cloud(out)) == meta["points"]
    capsys.readouterr()
    assert main(["scan", "-o", str(out), *fast]) == 2
    assert "exists already" in capsys.readouterr().err

    trimesh.creation.box((0.29, 0.1, 0.025)).export(tmp_path / "metres.stl")
    bad = tmp_path / "bad.ply"
    assert main(["scan", "--mesh", str(tmp_path / "metres.stl"), "-o", str(bad), *fast]) == 2
    assert "in metres" in capsys.readouterr().err
    assert not bad.exists() and not bad.with_suffix(".json").exists()
    with pytest.raises(SystemExit) as exit_:
        main(["scan", "--speed", "0", "-o", str(bad)])
    assert exit_.value.code == 2
    assert "must be a finite number > 0" in capsys.readouterr().err

    sole_dir = tmp_path / "sole"
    assert main(["sole", "--size", "38", "-o", str(sole_dir)]) == 0
    belt = tmp_path / "belt.ply"
    assert main(["scan", "--mesh", str(sole_dir / "sole.stl"), "-o", str(belt), "--frame", "belt",
                 "--random-pose", "--seed", "4", "--caster", "pybullet", "--noise", "0",
                 *fast]) == 0
    meta = json.loads(belt.with_suffix(".json").read_text())
    assert meta["frame"] == "belt" and meta["pose"] == vars(SolePose.random(_rng(4)))
