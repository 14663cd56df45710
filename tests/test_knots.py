"""Knots from rims and clouds: counts, frames, files, the CLI, and scans of generated soles."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from test_rim import synthetic_cloud  # the synthetic scan-like slab (tests/ is on sys.path)

import cell.cli
from cell.conveyor import SolePose
from cell.errors import InputError, KnotError, OutputExistsError
from cell.geometry import distance_to_loop, hausdorff, signed_area
from cell.io import write_point_cloud
from cell.knots import (
    KNOT_COLUMNS,
    Knots,
    fewest_knots,
    knots_from_cloud,
    planned_loop,
    read_knots_csv,
    resample_knots,
    scan_rim_points,
)
from cell.rim import Rim, extract_rim


def ellipse_rim(a: float = 120.0, b: float = 45.0, m: int = 1600) -> Rim:
    """A known rim: an ellipse at z = 10 + x / 20 (tilted top), CCW, starting at x = -a."""
    t = np.linspace(0, 2 * np.pi, m, endpoint=False)
    p = np.column_stack([-a * np.cos(t), -b * np.sin(t), 10 - a * np.cos(t) / 20])
    n = np.tile([-1 / 20, 0.0, 1.0], (m, 1)) / np.hypot(1 / 20, 1.0)
    return Rim(p, n, np.ones(m, bool))


@pytest.fixture(scope="module")
def slab():
    pts, truth = synthetic_cloud(np.random.default_rng(11), spacing=(0.4, 0.4))
    return pts, truth, extract_rim(pts)


# ---- knots on a known rim -------------------------------------------------------------------------
@pytest.mark.parametrize("n", [169, 85, 43, 4, 1000])
def test_resample_on_an_ellipse(n):
    rim = ellipse_rim()
    k = resample_knots(rim, n)
    assert k.n == n and k.positions.shape == (n, 3)
    np.testing.assert_allclose(k.positions[0], rim.points[0])  # starts at the heel
    assert np.argmin(k.positions[:, 0]) == 0
    xy = k.positions[:, :2]
    assert signed_area(xy) > 0  # CCW
    assert distance_to_loop(k.positions, rim.points).max() < 1e-9  # on the loop
    if n >= 43:
        assert k.spacing_cv < 0.05
    # frames: orthonormal, normal up along the surface, inward into the ellipse
    np.testing.assert_allclose(np.linalg.norm(k.tangents, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", k.tangents, k.normals), 0.0, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(k.inward, axis=1), 1.0, atol=1e-12)
    assert (k.normals[:, 2] > 0.99).all()
    assert (np.einsum("ij,ij->i", k.inward[:, :2], -xy) > 0).all()
    if n >= 85:  # the tangent is along the loop: parallel to the chord from knot i-1 to i+1
        chord = np.roll(k.positions, -1, axis=0) - np.roll(k.positions, 1, axis=0)
        cos = np.einsum("ij,ij->i", chord / np.linalg.norm(chord, axis=1, keepdims=True),
                        k.tangents)
        assert cos.min() > 0.999


@settings(max_examples=40, deadline=None, derandomize=True)
@given(a=st.floats(60.0, 160.0), ratio=st.floats(0.2, 0.8), n=st.integers(4, 400),
       turn=st.floats(-0.4, 0.4))
def test_resample_invariants(a, ratio, n, turn):
    # any ellipse-like loop, yawed: n knots on it, evenly spaced, from its smallest x, CCW
    rim = ellipse_rim(a, a * ratio)
    c, s = np.cos(turn), np.sin(turn)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    p = rim.points @ rot.T
    start = int(np.argmin(p[:, 0]))
    rim = Rim(np.roll(p, -start, 0), np.roll(rim.normals @ rot.T, -start, 0), rim.measured)
    k = resample_knots(rim, n)
    assert k.n == n and np.argmin(k.positions[:, 0]) == 0
    assert distance_to_loop(k.positions, rim.points).max() < 1e-9
    arc = rim.length_mm / n  # chords of equal arcs: never longer, and close where arcs are short
    assert np.all(k.spacing_mm <= arc + 1e-9)
    if arc < 0.2 * a * ratio**2:  # well below the tips' radius of curvature
        assert k.spacing_cv < 0.01
    xy = k.positions[:, :2]
    assert signed_area(xy) > 0
    np.testing.assert_allclose(np.linalg.norm(np.cross(k.normals, k.tangents), axis=1), 1.0,
                               atol=1e-9)


def test_bad_counts():
    rim = ellipse_rim(m=100)
    for bad in (3, 0, -5, 2.5, True, "85"):
        with pytest.raises(InputError, match="the number of knots must be an integer"):
            resample_knots(rim, bad)
    with pytest.raises(InputError, match="101 knots asked for, but the loop has only 100 points"):
        resample_knots(rim, 101)
    with pytest.raises(InputError, match="rim must be a Rim"):
        resample_knots(np.zeros((10, 3)), 5)


def test_knots_validate_their_frames():
    rim = ellipse_rim()
    k = resample_knots(rim, 8)
    with pytest.raises(KnotError, match=r"tangents\[2\] is not a unit vector"):
        t = k.tangents.copy()
        t[2] *= 2
        Knots(k.positions, t, k.normals)
    with pytest.raises(KnotError, match="knot 5: tangent and normal are not orthogonal"):
        nrm = k.normals.copy()
        nrm[5] = k.tangents[5]
        Knots(k.positions, k.tangents, nrm)
    with pytest.raises(KnotError, match=r"Knots.positions of shape \(N, 3\)"):
        Knots(k.positions[:, :2], k.tangents, k.normals)
    p = k.positions.copy()
    p[6, 2] = np.inf
    with pytest.raises(KnotError, match=r"Knots.positions\[6\] is not finite") as err:
        Knots(p, k.tangents, k.normals)
    assert err.value.index == 6
    with pytest.raises(KnotError, match="n >= 4"):
        Knots(k.positions[:3], k.tangents[:3], k.normals[:3])
    with pytest.raises(ValueError, match="read-only"):
        k.positions[0, 0] = 1.0


# ---- files -----------------------------------------------------------------------------------------
def test_csv_round_trip(tmp_path):
    k = resample_knots(ellipse_rim(), 43)
    path = k.to_csv(tmp_path / "knots.csv")
    assert path.read_text().splitlines()[0] == ",".join(KNOT_COLUMNS)
    assert len(path.read_text().splitlines()) == 44  # loop not repeated
    back = read_knots_csv(path)
    np.testing.assert_allclose(back.positions, k.positions, atol=1e-6)
    np.testing.assert_allclose(back.normals, k.normals, atol=1e-6)
    np.testing.assert_allclose(back.inward, k.inward, atol=1e-5)
    with pytest.raises(OutputExistsError, match="exists already"):
        k.to_csv(path)
    k.to_csv(path, force=True)


def test_csv_with_positions_only_and_bad_files(tmp_path):
    k = resample_knots(ellipse_rim(), 60)
    p = tmp_path / "xyz.csv"
    np.savetxt(p, k.positions, delimiter=",", header="x_mm,y_mm,z_mm", comments="")
    back = read_knots_csv(p)
    assert np.einsum("ij,ij->i", back.tangents, k.tangents).min() > 0.99
    assert (back.normals[:, 2] > 0.99).all()
    bad = tmp_path / "bad.csv"
    bad.write_text("x_mm,y_mm\n1,2\n")
    with pytest.raises(InputError, match="missing column.*z_mm"):
        read_knots_csv(bad)
    with pytest.raises(InputError, match="no such file"):
        read_knots_csv(tmp_path / "none.csv")
    rows = np.hstack([k.positions, k.tangents, 2 * k.normals])
    np.savetxt(bad, rows, delimiter=",", header=",".join(KNOT_COLUMNS), comments="")
    with pytest.raises(KnotError, match=r"bad.csv: Knots.normals\[0\] is not a unit vector"):
        read_knots_csv(bad)


# ---- from clouds --------------------------------------------------------------------------------
def test_knots_from_synthetic_cloud(slab):
    pts, truth, _ = slab
    for n in (169, 85, 43):
        k = knots_from_cloud(pts, n)
        d = distance_to_loop(k.positions, truth)
        assert d.mean() < 0.1 and d.max() < 0.3, (n, d.mean(), d.max())
        assert k.spacing_cv < 0.05
    again = knots_from_cloud(pts, 43)
    np.testing.assert_array_equal(again.positions, k.positions)  # deterministic


def test_fewer_points_than_knots():
    pts = np.random.default_rng(0).uniform(0, 10, (50, 3))
    with pytest.raises(InputError, match="50 points, fewer than the 85 knots"):
        knots_from_cloud(pts, 85)


def test_fewest_knots_within_tolerance(slab):
    _, _, rim = slab
    loose, tight = fewest_knots(rim, 0.5), fewest_knots(rim, 0.1)
    assert 4 <= loose < tight < 200
    for n, tol in ((loose, 0.5), (tight, 0.1)):
        path = planned_loop(resample_knots(rim, n).positions)
        assert distance_to_loop(path, rim.points).max() <= tol
        fewer = planned_loop(resample_knots(rim, n - 1).positions)
        assert hausdorff(fewer, rim.points) > tol
    assert resample_knots(rim, tolerance_mm=0.5).n == loose
    with pytest.raises(InputError, match="tolerance_mm must be > 0, got 0"):
        fewest_knots(rim, 0.0)


# ---- generated soles, scanned: accuracy against the ground truth ---------------------------------
def scanned(size, side, yaw, seed=0, margin=0.0):
    from cell.scanner import scan
    from cell.sole import SoleSpec, make_sole

    sole = make_sole(SoleSpec(size_eu=size, side=side), margin_mm=margin)
    pose = SolePose(0.0, 0.0, yaw)
    return sole, pose, scan(sole, pose=pose, rng=np.random.default_rng(seed))


def check_against_truth(sole, pose, sc, margin=0.0):
    from cell.rim import inset_rim

    for frame in ("sole", "belt"):
        pts = sc.points_sole if frame == "sole" else sc.points_belt
        rim = extract_rim(pts)
        loop = inset_rim(rim, pts, margin)
        for n in (169, 85, 43):
            k = resample_knots(loop, n)
            p = k.positions if frame == "sole" else pose.to_sole(k.positions)
            d = distance_to_loop(p, sole.glue_path)
            assert d.mean() <= 0.3 and d.max() <= 1.0, (frame, n, d.mean(), d.max())
            assert d.mean() <= 0.06 and d.max() <= 0.3  # what this project gets
            assert k.spacing_cv < 0.05


@pytest.mark.parametrize("size, side, yaw", [(36, "left", 30.0), (42, "right", 0.0),
                                             (47, "right", -25.0)])
def test_scan_to_knots_accuracy(size, side, yaw):
    check_against_truth(*scanned(size, side, yaw))


def test_scan_to_knots_with_margin():
    sole, pose, sc = scanned(40, "left", 15.0, margin=4.0)
    check_against_truth(sole, pose, sc, margin=4.0)


@pytest.mark.slow
@pytest.mark.parametrize("size", [36, 38, 40, 42, 44, 46, 47])
@pytest.mark.parametrize("side", ["left", "right"])
def test_scan_to_knots_accuracy_all_sizes(size, side):
    yaw = {36: -30.0, 38: 20.0, 40: -10.0, 42: 30.0, 44: 0.0, 46: -20.0, 47: 25.0}[size]
    check_against_truth(*scanned(size, side, yaw, seed=size))


def test_subsample_takes_every_kth_of_the_scanners_own_rim_points():
    """The paper's knots: 43 of the scanned rim points. On a yawed sole, one measured point per
    profile line and crossing, on the rim within the scan's scatter; every k-th of them."""
    from cell.rim import inset_rim

    sole, pose, sc = scanned(42, "left", 20.0, margin=3.0)
    pts = sc.points_belt
    rim = extract_rim(pts)
    raw_rim = scan_rim_points(rim, pts)
    # every point is a point of the scan, on the true rim within its scatter (ray spacing 0.25)
    assert len(raw_rim) == pytest.approx(2 * np.ptp(rim.points[:, 0]) / sc.line_spacing_mm, rel=0.1)
    assert np.isin(raw_rim[:, 0], pts[:, 0]).all()
    d = distance_to_loop(pose.to_sole(raw_rim), sole.rim)
    assert d.mean() < 0.2 and d.max() < 1.0
    # in loop order from the rim's start, one profile line per point and side
    order = np.argsort([np.argmin(np.linalg.norm(rim.points - q, axis=1)) for q in raw_rim[::50]])
    assert np.all(order == np.arange(len(order)))
    loop = inset_rim(rim, pts, 3.0)
    raw = scan_rim_points(rim, pts, loop=loop)
    assert len(raw) == len(raw_rim)
    knots = resample_knots(loop, 43, spacing="subsample", raw_points=raw)
    np.testing.assert_array_equal(knots.positions, raw[(np.arange(43) * len(raw)) // 43])
    d = distance_to_loop(pose.to_sole(knots.positions), sole.glue_path)
    assert d.mean() < 0.25 and d.max() < 1.0  # raw: noisier than arc (0.06 / 0.3 mm)
    # uneven like the scanner's lines: sparse at heel and toe, unlike arc
    assert knots.spacing_cv > 0.2 > resample_knots(loop, 43).spacing_cv
    assert knots_from_cloud(pts, 43, margin_mm=3.0, spacing="subsample").positions == \
        pytest.approx(knots.positions)
    with pytest.raises(InputError, match="give raw_points"):
        resample_knots(loop, 43, spacing="subsample")
    with pytest.raises(InputError, match="43 knots asked for, but the loop has only 10"):
        resample_knots(loop, 43, spacing="subsample", raw_points=raw[:10])


# ---- CLI ------------------------------------------------------------------------------------------
def test_cli_knots_from_cloud(tmp_path, slab, capsys):
    pts, truth, _ = slab
    cloud = write_point_cloud(tmp_path / "cloud.ply", pts)
    out, fig = tmp_path / "knots.csv", tmp_path / "knots.png"
    assert cell.cli.main(["knots", str(cloud), "-o", str(out), "--n", "43", "--plot",
                          str(fig)]) == 0
    assert "43 knots" in capsys.readouterr().out
    k = read_knots_csv(out)
    assert k.n == 43 and distance_to_loop(k.positions, truth).max() < 0.3
    assert fig.stat().st_size > 10_000
    assert cell.cli.main(["knots", str(cloud), "-o", str(out)]) == 2  # no clobbering
    assert "exists already" in capsys.readouterr().err
    assert cell.cli.main(["knots", str(cloud), "-o", str(out), "--force", "--margin", "3",
                          "--tolerance", "0.3"]) == 0
    k3 = read_knots_csv(out)
    assert 4 <= k3.n < 85
    assert np.median(distance_to_loop(k3.positions, truth)) == pytest.approx(3.0, abs=0.15)


def test_cli_knots_bad_input(tmp_path, capsys):
    assert cell.cli.main(["knots", "-o", str(tmp_path / "k.csv")]) == 2
    assert "either a point cloud" in capsys.readouterr().err
    assert cell.cli.main(["knots", str(tmp_path / "none.ply"), "-o", str(tmp_path / "k.csv")]) == 2
    assert "no such file" in capsys.readouterr().err
    empty = tmp_path / "empty.csv"
    empty.write_text("x_mm,y_mm,z_mm\n")
    assert cell.cli.main(["knots", str(empty), "-o", str(tmp_path / "k.csv")]) == 2
    with pytest.raises(SystemExit):
        cell.cli.main(["knots", str(empty), "-o", str(tmp_path / "k.csv"), "--n", "3"])
    assert not (tmp_path / "k.csv").exists()


def test_cli_knots_from_mesh(tmp_path):
    from cell.sole import SoleSpec, make_sole

    sole = make_sole(SoleSpec(size_eu=38, side="left"))
    paths = sole.save(tmp_path / "sole")
    out = tmp_path / "knots.csv"
    assert cell.cli.main(["knots", "--mesh", str(paths["mesh"]), "-o", str(out), "--n",
                          "85"]) == 0
    k = read_knots_csv(out)
    d = distance_to_loop(k.positions, sole.glue_path)  # the mesh's coordinates = sole frame
    assert k.n == 85 and d.mean() < 0.06 and d.max() < 0.3
