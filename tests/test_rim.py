"""Rim extraction: synthetic clouds with known rims, ordering invariants, bad input.

The synthetic clouds are made here with numpy, the way a laser-line profiler sees a slab: a
lattice of points (profile lines x lines) on the belt, on an ellipse-like top surface with heel
rise and a concave medial arch, and on a drafted side wall, with depth noise.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from matplotlib.path import Path
from scipy.spatial import cKDTree

from cell.errors import InputError, RimError, ScanError
from cell.geometry import distance_to_loop, loop_length, resample_loop
from cell.rim import Rim, RimSettings, extract_rim, inset_rim

LENGTH, WIDTH = 220.0, 85.0


def outline(n: int = 12000, arch: float = 10.0, length: float = LENGTH,
            width: float = WIDTH) -> np.ndarray:
    """(n, 2) ellipse-like outline, CCW from +z, starting at the heel (x = -length / 2); the
    +y side pulled in by a Gaussian ``arch`` mm deep (a concave medial arch)."""
    t = np.linspace(0.0, 2 * np.pi, n, endpoint=False)
    x, y = -length / 2 * np.cos(t), -width / 2 * np.sin(t)
    y = np.where(y > 0, y - arch * np.exp(-(((x - 5.0) / 35.0) ** 2)), y)
    return np.column_stack([x, y])


def top_height(xy: np.ndarray, cup: float = 0.0, dist=None) -> np.ndarray:
    """Top surface: 18 mm, heel 5 mm higher, a little crown; a cup edge ``cup`` mm high."""
    u = xy[:, 0] / LENGTH
    z = 18.0 - 5.0 * u + 4.0 * u * u - 0.0008 * xy[:, 1] ** 2
    if cup:
        c = np.clip(1.0 - dist / 5.0, 0.0, 1.0)
        z = z + cup * c * c * (3 - 2 * c)
    return z


def synthetic_cloud(rng: np.random.Generator, *, spacing=(0.3, 0.3), noise: float = 0.05,
                    arch: float = 10.0, draft_deg: float = 6.0, cup: float = 0.0,
                    yaw_deg: float = 0.0, shift=(0.0, 0.0), belt: bool = True,
                    missing_lines=None):
    """A scan-like cloud of the slab and its true rim.

    Args:
        spacing: (along the belt x, across y) lattice spacing in mm.
        yaw_deg, shift: the slab's pose on the belt.
        missing_lines: (x_from, x_to) in mm: profile lines lost there (nothing measured).

    Returns:
        (points (N, 3) in the belt frame, rim (M, 3) in the same frame, CCW from the heel).
    """
    o = outline(arch=arch)
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    rot = np.array([[c, -s], [s, c]])
    half = np.abs(rot) @ [LENGTH / 2, WIDTH / 2] + 15  # the belt around the yawed slab
    gx = np.arange(-half[0], half[0], spacing[0]) + shift[0] + rng.uniform(0, spacing[0])
    gy = np.arange(-half[1], half[1], spacing[1]) + shift[1]
    if missing_lines is not None:
        gx = gx[(gx < missing_lines[0]) | (gx > missing_lines[1])]
    world = np.stack(np.meshgrid(gx, gy, indexing="ij"), -1).reshape(-1, 2)
    local = (world - shift) @ rot  # rot.T @ (p - shift)
    x, y = local[:, 0], local[:, 1]
    half_w = WIDTH / 2 * np.sqrt(np.clip(1 - (2 * x / LENGTH) ** 2, 0, None))
    inside = (np.abs(x) < LENGTH / 2) & (y > -half_w) & (
        y < half_w - arch * np.exp(-(((x - 5.0) / 35.0) ** 2)))
    dense = resample_loop(o, 24000)
    dist = cKDTree(dense).query(local, distance_upper_bound=6.0)[0]  # wall and cup: < 6 mm
    z = np.zeros(len(local))
    z[inside] = top_height(local[inside], cup, dist[inside])
    wall = ~inside & (dist < 6.0)
    if draft_deg > 0:  # the wall leans out downward: seen from above over height * tan(draft)
        zw = top_height(local[wall], cup, np.zeros(wall.sum())) - dist[wall] / np.tan(
            np.radians(draft_deg))
        z[wall] = np.maximum(zw, 0.0)
    pts = np.column_stack([world, z])
    if not belt:
        pts = pts[z > 0]
    pts[:, 2] += rng.normal(0.0, noise, len(pts))
    rim = np.column_stack([o @ rot.T + shift, top_height(o, cup, np.zeros(len(o)))])
    return pts, rim


def signed_inward(rim_found: np.ndarray, rim_true: np.ndarray) -> np.ndarray:
    """Horizontal distance of found rim points to the true outline, + inside, - outside."""
    flat = np.column_stack([rim_true[:, :2], np.zeros(len(rim_true))])
    d = distance_to_loop(np.column_stack([rim_found[:, :2], np.zeros(len(rim_found))]), flat)
    return np.where(Path(rim_true[:, :2]).contains_points(rim_found[:, :2]), d, -d)


def self_intersects(xy: np.ndarray) -> bool:
    """Whether the closed polyline crosses itself (segments that are not neighbours)."""
    a, b = xy, np.roll(xy, -1, axis=0)
    m = len(xy)

    def orient(p, q, r):
        return np.sign((q[..., 0] - p[..., 0]) * (r[..., 1] - p[..., 1])
                       - (q[..., 1] - p[..., 1]) * (r[..., 0] - p[..., 0]))

    for i in range(0, m, 256):
        pa, pb = a[i:i + 256, None], b[i:i + 256, None]
        hit = ((orient(pa, pb, a[None]) != orient(pa, pb, b[None]))
               & (orient(a[None], b[None], pa) != orient(a[None], b[None], pb)))
        idx = np.arange(i, min(i + 256, m))[:, None]
        gap = np.abs(idx - np.arange(m)[None]) % m
        hit &= (gap > 1) & (gap < m - 1)
        if hit.any():
            return True
    return False


@pytest.fixture(scope="module")
def slab():
    """The default synthetic slab (0.3 mm lattice, sigma 0.05 mm) and its extracted rim."""
    pts, truth = synthetic_cloud(np.random.default_rng(7))
    return pts, truth, extract_rim(pts)


# ---- accuracy on known rims -------------------------------------------------------------------
def test_slab_rim_is_accurate_and_not_shrunk(slab):
    pts, truth, rim = slab
    d = distance_to_loop(rim.points, truth)
    assert d.mean() < 0.06 and d.max() < 0.3, (d.mean(), d.max())
    bias = signed_inward(rim.points, truth).mean()
    assert abs(bias) < 0.05, bias  # the issue allows 0.1 mm of inward bias
    assert rim.length_mm == pytest.approx(loop_length(truth), rel=2e-3)
    assert rim.measured.all()
    assert rim.belt_plane is not None and rim.belt_plane[2] == pytest.approx(1.0, abs=1e-4)
    assert np.median(np.linalg.norm(np.diff(rim.points, axis=0), axis=1)) == pytest.approx(
        0.5, rel=0.02)


def test_slab_normals_point_up_and_match_the_surface(slab):
    _, truth, rim = slab
    assert (rim.normals[:, 2] > 0.9).all()
    np.testing.assert_allclose(np.linalg.norm(rim.normals, axis=1), 1.0, atol=1e-9)
    # the top surface tilts ~1.3 deg about y (heel rise) and its crown up to 4 deg about x
    h = 1e-3
    xy = rim.points[:, :2]
    gx = (top_height(xy + [h, 0]) - top_height(xy - [h, 0])) / (2 * h)
    gy = (top_height(xy + [0, h]) - top_height(xy - [0, h])) / (2 * h)
    true_n = np.column_stack([-gx, -gy, np.ones(len(xy))])
    true_n /= np.linalg.norm(true_n, axis=1, keepdims=True)
    ang = np.degrees(np.arccos(np.clip(np.sum(true_n * rim.normals, axis=1), -1, 1)))
    assert ang.mean() < 2.5 and ang.max() < 8.0, (ang.mean(), ang.max())


def test_concave_arch_is_followed():
    pts, truth = synthetic_cloud(np.random.default_rng(1), arch=20.0)
    rim = extract_rim(pts)
    assert distance_to_loop(rim.points, truth).max() < 0.3
    # at the arch the rim is 20 mm inside the ellipse: a convex hull would miss it
    arch = rim.points[(np.abs(rim.points[:, 0] - 5.0) < 2) & (rim.points[:, 1] > 0)]
    assert len(arch) and np.all(np.abs(arch[:, 1] - (WIDTH / 2 - 20.0)) < 0.3), arch[:, 1]


def test_sparse_noisy_cloud():
    pts, truth = synthetic_cloud(np.random.default_rng(2), spacing=(0.7, 0.6), noise=0.12)
    rim = extract_rim(pts, RimSettings(noise_mm=0.12))
    d = distance_to_loop(rim.points, truth)
    assert len(pts) < 90_000
    assert d.mean() < 0.25 and d.max() < 1.0, (d.mean(), d.max())


def test_missing_profile_lines_are_bridged_and_flagged():
    pts, truth = synthetic_cloud(np.random.default_rng(3), missing_lines=(30.0, 33.0))
    rim = extract_rim(pts)
    d = distance_to_loop(rim.points, truth)
    assert d.max() < 0.35, d.max()
    gap = ~rim.measured
    assert gap.any() and np.all((rim.points[gap, 0] > 28.0) & (rim.points[gap, 0] < 35.0))


def test_cup_edge_and_yaw():
    pts, truth = synthetic_cloud(np.random.default_rng(4), cup=3.0, yaw_deg=25.0,
                                 shift=(12.0, -20.0))
    rim = extract_rim(pts)
    d = distance_to_loop(rim.points, truth)
    assert d.mean() < 0.1 and d.max() < 0.4, (d.mean(), d.max())
    assert (rim.normals[:, 2] > 0.95).mean() > 0.95  # the rim of a cup edge is its flat top


def test_cloud_without_belt():
    pts, truth = synthetic_cloud(np.random.default_rng(5), belt=False)
    rim = extract_rim(pts)
    assert rim.belt_plane is None
    assert distance_to_loop(rim.points, truth).max() < 0.3


# ---- ordering invariants ------------------------------------------------------------------------
def check_loop_invariants(rim: Rim):
    xy = rim.points[:, :2]
    x, y = xy[:, 0], xy[:, 1]
    assert 0.5 * np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) > 0  # counter-clockwise
    assert np.argmin(x) == 0  # starts at the heel (smallest x)
    assert not np.allclose(rim.points[0], rim.points[-1])  # not repeated
    step = np.linalg.norm(np.roll(rim.points, -1, axis=0) - rim.points, axis=1)
    assert step.std() / step.mean() < 0.05
    assert not self_intersects(xy[::2])


@settings(max_examples=6, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(yaw=st.floats(-30.0, 30.0), arch=st.floats(0.0, 20.0), dx=st.floats(-20.0, 20.0),
       dy=st.floats(-20.0, 20.0))
def test_ordering_invariants(yaw, arch, dx, dy):
    pts, truth = synthetic_cloud(np.random.default_rng(0), spacing=(0.5, 0.5), yaw_deg=yaw,
                                 arch=arch, shift=(dx, dy))
    rim = extract_rim(pts)
    check_loop_invariants(rim)
    assert distance_to_loop(rim.points, truth).max() < 0.6


def test_deterministic(slab):
    pts, _, rim = slab
    again = extract_rim(pts)
    np.testing.assert_array_equal(again.points, rim.points)
    np.testing.assert_array_equal(again.normals, rim.normals)


def test_point_order_does_not_matter(slab):
    pts, truth, rim = slab
    shuffled = extract_rim(pts[np.random.default_rng(0).permutation(len(pts))])
    assert distance_to_loop(shuffled.points, rim.points).max() < 0.05


# ---- the glue path inside the rim ---------------------------------------------------------------
def test_inset_follows_the_top_surface():
    pts, truth = synthetic_cloud(np.random.default_rng(6), draft_deg=0.0)
    rim = extract_rim(pts)
    glue = inset_rim(rim, pts, 5.0)
    assert glue.margin_mm == 5.0 and inset_rim(rim, pts, 0.0) is rim
    # truth: the outline moved 5 mm inward (the top is nearly flat: 5 mm along it ~ 5 mm across)
    o = outline()
    t = np.roll(o, -1, axis=0) - np.roll(o, 1, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    inner = o + 5.0 * np.column_stack([-t[:, 1], t[:, 0]])
    true_glue = np.column_stack([inner, top_height(inner)])
    d = distance_to_loop(glue.points, true_glue)
    assert d.mean() < 0.08 and d.max() < 0.3, (d.mean(), d.max())
    assert np.median(distance_to_loop(glue.points, rim.points)) == pytest.approx(5.0, abs=0.05)
    check_loop_invariants(glue)


def test_inset_bad_margin(slab):
    pts, _, rim = slab
    for bad in (-1.0, 25.0, float("nan")):
        with pytest.raises(InputError, match=r"margin_mm must be (in \[0, 20\]|a finite)"):
            inset_rim(rim, pts, bad)


# ---- bad input ------------------------------------------------------------------------------------
def test_empty_cloud():
    with pytest.raises(ScanError, match="empty"):
        extract_rim(np.zeros((0, 3)))


def test_bad_shape_and_nan():
    with pytest.raises(InputError, match=r"shape \(N, 3\)"):
        extract_rim(np.zeros((10, 2)))
    pts = np.zeros((10, 3))
    pts[4, 1] = np.nan
    with pytest.raises(InputError, match=r"cloud\[4\] is not finite") as err:
        extract_rim(pts)
    assert err.value.index == 4


def test_belt_only_has_no_sole(rng):
    g = np.stack(np.meshgrid(np.arange(0, 200, 0.5), np.arange(0, 100, 0.5)), -1).reshape(-1, 2)
    belt = np.column_stack([g, rng.normal(0, 0.05, len(g))])
    with pytest.raises(ScanError, match="no sole on the belt"):
        extract_rim(belt)
    belt[:50, 2] += 10.0  # a few specks above it
    with pytest.raises(ScanError, match="no sole on the belt"):
        extract_rim(belt)


def test_two_soles(rng):
    a, _ = synthetic_cloud(rng, spacing=(0.6, 0.6))
    b = a[a[:, 2] > 1.0] + [0.0, WIDTH + 30.0, 0.0]
    with pytest.raises(ScanError, match=r"2 soles in the cloud .*scan one sole at a time"):
        extract_rim(np.vstack([a, b]))


def test_rim_not_closable_names_the_gap():
    # 15 mm of profile lines lost: more than max_gap_mm of rim without points, twice
    pts, _ = synthetic_cloud(np.random.default_rng(8), spacing=(0.5, 0.5),
                             missing_lines=(40.0, 55.0))
    with pytest.raises(RimError, match=r"cannot be closed: 1[4-7] mm of it have no scan points"
                                       r".*x=4\d\.\d") as err:
        extract_rim(pts)
    assert 40.0 < err.value.gap_at[0] < 55.0


def test_occluded_bite_is_refused():
    pts, truth = synthetic_cloud(np.random.default_rng(9), spacing=(0.5, 0.5))
    centre = truth[np.argmin(np.abs(truth[:, 0] - 40.0) + 1e3 * (truth[:, 1] > 0)), :2]
    pts = pts[np.linalg.norm(pts[:, :2] - centre, axis=1) > 12.0]  # nothing seen there
    with pytest.raises(RimError, match="cannot be closed") as err:
        extract_rim(pts)
    assert np.linalg.norm(err.value.gap_at[:2] - centre) < 15.0


def test_bad_settings():
    with pytest.raises(InputError, match="RimSettings.voxel_mm must be > 0, got 0"):
        RimSettings(voxel_mm=0)
    with pytest.raises(InputError, match=r"top_angle_deg must be in \(0, 90\), got 90"):
        RimSettings(top_angle_deg=90)
    with pytest.raises(InputError, match=r"noise_mm must be in \[0, 2\]"):
        RimSettings(noise_mm=-0.1)


# ---- loop helpers --------------------------------------------------------------------------------
def test_twiced_smoothing_does_not_shrink_a_curve():
    from cell.rim import _smooth_loop

    t = np.linspace(0, 2 * np.pi, 157, endpoint=False)  # 1 mm samples on a 25 mm circle
    circle = 25.0 * np.column_stack([np.cos(t), np.sin(t)])
    plain = np.linalg.norm(_smooth_loop(circle, 2.0, twice=False), axis=1).mean()
    twiced = np.linalg.norm(_smooth_loop(circle, 2.0), axis=1).mean()
    assert 25.0 - plain == pytest.approx(0.08, abs=0.01)  # sigma^2 / (2 R)
    assert abs(25.0 - twiced) < 0.002


def test_cloud_in_metres_is_refused(slab):
    pts, _, _ = slab
    with pytest.raises(InputError, match="in metres.*scale by 1000"):
        extract_rim(pts / 1000.0)


def test_rim_checks_its_arrays():
    with pytest.raises(InputError, match=r"Expected Rim.normals of shape \(10, 3\), got \(9, 3\)"):
        Rim(np.zeros((10, 3)), np.zeros((9, 3)), np.ones(10, bool))
    with pytest.raises(InputError, match="Rim.points needs at least 4 rows"):
        Rim(np.zeros((3, 3)), np.zeros((3, 3)), np.ones(3, bool))
    with pytest.raises(InputError, match=r"Rim.measured of shape \(10,\)"):
        Rim(np.zeros((10, 3)), np.zeros((10, 3)), np.ones(9, bool))


# -- the glue path's vectorised helpers: the same numbers as what they replaced ------------------
@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 400), scale=st.floats(3.0, 120.0))
def test_inside_is_matplotlib_contains_points(seed, n, scale):
    """_inside (even-odd scanlines) against matplotlib's Path.contains_points it replaced."""
    from cell.rim import _inside

    rng = np.random.default_rng(seed)
    a = np.sort(rng.uniform(0, 2 * np.pi, n))
    r = scale * rng.uniform(0.3, 1.0, n)
    xy = np.column_stack([r * np.cos(a), r * np.sin(a)]) + scale + 2.3
    shape = np.ceil(xy.max(axis=0) + 2).astype(int) + 1
    cells = np.stack(np.meshgrid(*(np.arange(k) + 0.5 for k in shape), indexing="ij"), -1)
    expected = Path(xy).contains_points(cells.reshape(-1, 2)).reshape(shape)
    np.testing.assert_array_equal(_inside(xy, shape), expected)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), rows=st.integers(1, 30), m=st.integers(2, 40))
def test_interp_rows_is_np_interp_to_the_last_bit(seed, rows, m):
    from cell.rim import _interp_rows

    rng = np.random.default_rng(seed)
    xp = np.cumsum(rng.uniform(0.01, 2.0, (rows, m)), axis=1)
    fp = rng.normal(0, 5, (rows, m))
    x = rng.uniform(xp[:, 0] - 1, xp[:, -1] + 1)
    x[::3] = xp[::3, rng.integers(0, m)]  # on a sample point exactly
    expected = [np.interp(x[i], xp[i], fp[i]) for i in range(rows)]
    np.testing.assert_array_equal(_interp_rows(x, xp, fp), expected)
