"""Bead quality: the cross-section model, synthetic beads of known width, gaps and offset, files."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cell.dispenser import Deposit
from cell.errors import InputError, LimitError, OutputExistsError
from cell.quality import (
    BeadModel,
    measure_bead,
    measure_deposit,
    plot_bead_profile,
    render_bead_top_view,
)

EXACT = BeadModel(contact_angle_deg=90.0, levelling_mm=0.0)  # half-disc beads, no levelling


# -- problem factories ----------------------------------------------------------------------------
def square(side=100.0, step=1.0):
    """A closed square path (side mm, z = 0), counter-clockwise from above, from the heel side."""
    u = np.arange(0.0, side, step)
    h = side / 2
    return np.concatenate([
        np.column_stack([np.full_like(u, -h), h - u, 0 * u]),
        np.column_stack([u - h, np.full_like(u, -h), 0 * u]),
        np.column_stack([np.full_like(u, h), u - h, 0 * u]),
        np.column_stack([h - u, np.full_like(u, h), 0 * u]),
    ])


def circle(radius=60.0, n=3600, clockwise=False):
    """A closed circle path (z = 0) starting at the heel (-radius, 0)."""
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False) * (-1 if clockwise else 1) + np.pi
    return np.column_stack([radius * np.cos(th), radius * np.sin(th), np.zeros(n)])


def along(path, s, lateral=0.0):
    """Points at arc lengths s (mm) on the closed polyline, moved ``lateral`` mm to its left."""
    seg = np.roll(path, -1, axis=0) - path
    length = np.linalg.norm(seg, axis=1)
    cum = np.concatenate([[0.0], np.cumsum(length)])
    k = np.searchsorted(cum, s, side="right") - 1
    f = (s - cum[k]) / length[k]
    t = seg[k] / length[k, None]
    left = np.column_stack([-t[:, 1], t[:, 0], np.zeros(len(t))])
    return path[k] + f[:, None] * seg[k] + np.asarray(lateral, dtype=float).reshape(-1, 1) * left


def uniform_s(start, stop, per_mm=10):
    """Arc lengths evenly spread in [start, stop), ``per_mm`` per mm, none on a bin edge."""
    n = int(round((stop - start) * per_mm))
    return start + (np.arange(n) + 0.5) / per_mm


# -- the cross-section model ---------------------------------------------------------------------
def test_cross_section_factors_of_a_half_disc_and_a_flat_bead():
    assert EXACT.area_factor == pytest.approx(math.pi / 8, rel=1e-14)
    assert EXACT.variance_factor == pytest.approx(1 / 16, rel=1e-10)
    flat = BeadModel(contact_angle_deg=0.01)
    assert flat.variance_factor == pytest.approx(1 / 20, rel=1e-6)  # a parabola's
    # a 40 deg segment: area = r^2 (th - sin th cos th) with r = (w/2) / sin th
    th = math.radians(40.0)
    r = 0.5 / math.sin(th)
    assert BeadModel(contact_angle_deg=40).area_factor == pytest.approx(
        r * r * (th - math.sin(th) * math.cos(th)), rel=1e-12)


@settings(max_examples=60, deadline=None)
@given(angle=st.floats(1.0, 90.0), w=st.floats(0.2, 20.0), sigma=st.floats(0.0, 3.0))
def test_width_inverts_the_cross_section_and_adds_scatter(angle, w, sigma):
    m = BeadModel(contact_angle_deg=angle)
    assert float(m.width_mm(m.area_factor * w * w)) == pytest.approx(w, rel=1e-12)
    wide = float(m.width_mm(m.area_factor * w * w, sigma ** 2))
    assert wide == pytest.approx(math.sqrt(w * w + sigma ** 2 / m.variance_factor), rel=1e-12)
    assert wide >= w * (1 - 1e-12)


# -- synthetic beads -----------------------------------------------------------------------------
def test_an_even_bead_has_its_width_everywhere_and_no_gap():
    path = square()
    s = uniform_s(0.0, 400.0)
    per_mm = EXACT.area_factor * 4.0 ** 2  # mm^3 per mm for a 4 mm half-disc bead
    rep = measure_bead(along(path, s), np.full(len(s), per_mm / 10), path, model=EXACT)
    assert rep.path_length_mm == pytest.approx(400.0) and len(rep.s_mm) == 400
    assert rep.bin_mm == pytest.approx(1.0)
    np.testing.assert_allclose(rep.volume_mm3, per_mm, rtol=1e-12)
    np.testing.assert_allclose(rep.width_mm, 4.0, rtol=1e-12)
    assert rep.coverage == 1.0 and rep.gaps_count == 0 and rep.longest_gap_mm == 0.0
    assert rep.width_stats == pytest.approx(
        {"mean": 4.0, "std": 0.0, "min": 4.0, "max": 4.0, "max_deviation": 0.0}, abs=1e-12)
    assert rep.offset_stats["max_abs"] == pytest.approx(0.0, abs=1e-12)
    assert rep.total_volume_mm3 == pytest.approx(400 * per_mm)


def test_gaps_are_counted_and_measured_including_one_across_the_start():
    path = square()
    s = uniform_s(0.0, 400.0)
    hole = ((s >= 100) & (s < 110)) | ((s >= 200) & (s < 203)) | (s >= 395) | (s < 2)
    rep = measure_bead(along(path, s[~hole]), np.full((~hole).sum(), 0.1), path, model=EXACT)
    assert rep.gaps_count == 3
    assert rep.longest_gap_mm == pytest.approx(10.0)
    np.testing.assert_allclose(rep.gaps_mm, [[100, 10], [200, 3], [395, 7]])
    assert rep.coverage == pytest.approx(380 / 400)
    assert not rep.covered[[0, 1, 100, 109, 200, 202, 395, 399]].any()
    assert rep.covered[[2, 99, 110, 199, 203, 394]].all()
    np.testing.assert_allclose(rep.width_mm[~rep.covered], 0.0)
    d = rep.to_dict()
    assert d["gaps_mm"][2] == {"start": 395.0, "length": 7.0}


def test_lateral_scatter_widens_the_bead_by_the_stated_model():
    # a bead on the four straight sides only (5 mm from each corner), droplets alternately
    # a = 0.6 mm left and right of the path: lateral variance a^2, mean offset 0
    path = square()
    a = 0.6
    s = np.concatenate([uniform_s(100.0 * k + 5, 100.0 * k + 95) for k in range(4)])
    side = np.where(np.arange(len(s)) % 2 == 0, a, -a)
    per_mm = EXACT.area_factor * 3.0 ** 2
    rep = measure_bead(along(path, s, side), np.full(len(s), per_mm / 10), path, model=EXACT)
    expect = math.sqrt(3.0 ** 2 + 16 * a * a)  # c(90 deg) = 1/16
    np.testing.assert_allclose(rep.width_mm[rep.covered], expect, rtol=1e-12)
    np.testing.assert_allclose(rep.offset_mm[rep.covered], 0.0, atol=1e-12)
    assert rep.gaps_count == 4 and rep.longest_gap_mm == pytest.approx(10.0)
    assert rep.coverage == pytest.approx(0.9)
    np.testing.assert_allclose(rep.gaps_mm, [[95, 10], [195, 10], [295, 10], [395, 10]])


def test_more_glue_per_mm_gives_a_wider_bead():
    # half the loop at half the speed (twice the volume per mm): sqrt(2) wider
    path = square()
    s = uniform_s(0.0, 400.0)
    vol = np.where(s < 200, 0.2, 0.1)
    rep = measure_bead(along(path, s), vol, path, model=EXACT)
    np.testing.assert_allclose(rep.width_mm[:200] / rep.width_mm[200:], math.sqrt(2), rtol=1e-12)
    assert rep.width_stats["max_deviation"] == pytest.approx(
        (rep.width_stats["max"] - rep.width_stats["min"]) / 2)


def test_levelling_averages_the_volume_over_its_window():
    path = square()
    s = uniform_s(0.0, 400.0)
    vol = np.where((s >= 50) & (s < 51), 0.2, 0.1)  # one bin with twice the glue
    plain = measure_bead(along(path, s), vol, path, model=EXACT)
    level = measure_bead(along(path, s), vol, path,
                         model=BeadModel(contact_angle_deg=90.0, levelling_mm=3.0))
    w0 = plain.width_mm[0]
    assert plain.width_mm[50] == pytest.approx(w0 * math.sqrt(2))
    np.testing.assert_allclose(level.width_mm[49:52], w0 * math.sqrt(4 / 3), rtol=1e-12)
    np.testing.assert_allclose(np.delete(level.width_mm, [49, 50, 51]), w0, rtol=1e-12)
    np.testing.assert_allclose(level.volume_mm3, plain.volume_mm3)  # raw volume kept
    # levelling does not thin a bead's ends at a gap
    keep = (s < 100) | (s >= 110)
    gap = measure_bead(along(path, s[keep]), np.full(keep.sum(), 0.1), path,
                       model=BeadModel(contact_angle_deg=90.0, levelling_mm=5.0))
    np.testing.assert_allclose(gap.width_mm[gap.covered], w0, rtol=1e-12)


@pytest.mark.parametrize("shift, clockwise, give_inward, expect", [
    (0.7, False, False, 0.7),     # moved to the centre of a counter-clockwise loop: inward
    (-0.4, False, False, -0.4),   # moved outward
    (0.7, True, True, 0.7),       # a clockwise loop with its inward direction given
    (0.7, True, False, -0.7),     # ... and without: normal x tangent points outward then
])
def test_offset_is_signed_along_the_inward_direction(shift, clockwise, give_inward, expect):
    radius = 60.0
    path = circle(radius, clockwise=clockwise)
    phi = np.linspace(0.0, 2 * np.pi, 20000, endpoint=False)
    r = radius - shift
    pts = np.column_stack([r * np.cos(phi), r * np.sin(phi), np.zeros_like(phi)])
    inward = -path / radius if give_inward else None
    rep = measure_bead(pts, np.full(len(pts), 0.01), path, inward=inward, model=EXACT)
    assert rep.coverage == 1.0
    # the polyline's chords sit 60 (1 - cos(pi / 3600)) = 2.3e-5 mm inside the circle
    assert rep.offset_stats["mean"] == pytest.approx(expect, abs=1e-4)
    assert rep.offset_stats["std"] < 1e-4


def test_surface_normals_define_the_lateral_direction_on_a_tilted_sole():
    tilt = Rotation.from_euler("x", 30, degrees=True)
    path = tilt.apply(circle(50.0))
    normal = np.tile(tilt.apply([0.0, 0.0, 1.0]), (len(path), 1))
    phi = np.linspace(0.0, 2 * np.pi, 10000, endpoint=False)
    # 0.5 mm towards the centre in the tilted plane, and 1.5 mm up along the normal (height
    # does not count as offset)
    flat = np.column_stack([49.5 * np.cos(phi), 49.5 * np.sin(phi), np.full_like(phi, 1.5)])
    rep = measure_bead(tilt.apply(flat), np.full(len(phi), 0.01), path,
                       surface_normals=normal, model=EXACT)
    assert rep.offset_stats["mean"] == pytest.approx(0.5, abs=1e-4)
    assert rep.coverage == 1.0


@settings(max_examples=20, deadline=None)
@given(yaw=st.floats(-180, 180), roll=st.floats(-40, 40), dx=st.floats(-500, 500),
       dy=st.floats(-500, 500), dz=st.floats(-100, 100))
def test_a_rigid_motion_of_path_and_glue_changes_nothing(yaw, roll, dx, dy, dz):
    path = circle(45.0, n=900)
    rng = np.random.default_rng(5)
    phi = rng.uniform(0.0, 2 * np.pi, 3000)
    r = 45.0 + rng.normal(0.2, 0.4, len(phi))
    pts = np.column_stack([r * np.cos(phi), r * np.sin(phi), rng.uniform(0, 1, len(phi))])
    vol = rng.uniform(0.05, 0.15, len(phi))
    base = measure_bead(pts, vol, path)
    move = Rotation.from_euler("zx", [yaw, roll], degrees=True)
    normal = np.tile(move.apply([0.0, 0.0, 1.0]), (len(path), 1))
    moved = measure_bead(move.apply(pts) + [dx, dy, dz], vol, move.apply(path) + [dx, dy, dz],
                         surface_normals=normal)
    np.testing.assert_allclose(moved.volume_mm3, base.volume_mm3, atol=1e-9)
    np.testing.assert_allclose(moved.width_mm, base.width_mm, atol=1e-7)
    np.testing.assert_allclose(moved.offset_mm, base.offset_mm, atol=1e-7)


def test_glue_far_from_the_path_is_off_path_not_bead():
    path = square()
    s = uniform_s(0.0, 400.0)
    pts = along(path, s)
    far = np.arange(len(s)) % 2 == 0
    pts[far] += [0.0, 0.0, 20.0]  # 20 mm above the path: beyond capture_mm = 10
    rep = measure_bead(pts, np.full(len(s), 0.1), path, model=EXACT)
    assert rep.off_path_fraction == pytest.approx(0.5)
    assert rep.total_volume_mm3 == pytest.approx(0.5 * 400.0)
    np.testing.assert_allclose(rep.volume_mm3, 0.5, rtol=1e-12)


def test_no_glue_is_one_gap_round_the_whole_path():
    path = square()
    rep = measure_bead(np.zeros((0, 3)), np.zeros(0), path, missed_fraction=1.0)
    assert rep.coverage == 0.0 and rep.gaps_count == 1
    assert rep.longest_gap_mm == pytest.approx(400.0)
    assert rep.width_stats["max"] == 0.0 and rep.glue_missed_fraction == 1.0


def test_measure_deposit_uses_the_body_frame_and_the_missed_share():
    path = square()
    s = uniform_s(0.0, 400.0)
    local = along(path, s)
    k = len(s)
    dep = Deposit(points_mm=local + [800.0, 0.0, 0.0], points_body_mm=local,
                  volumes_mm3=np.full(k, 0.1), emit_times_s=np.zeros(k), land_times_s=np.zeros(k),
                  hit_body=np.zeros(k, dtype=int), missed_points_mm=np.zeros((1000, 3)),
                  missed_body=np.full(1000, 2), emitted_count=k + 1000, droplet_volume_mm3=0.1)
    rep = measure_deposit(dep, path, model=EXACT)
    assert rep.coverage == 1.0
    assert rep.glue_missed_fraction == pytest.approx(1000 / 5000)
    assert rep.to_dict()["pump_saturation"]["underdosed_length_mm"] == 0.0
    # a saturated pump's shortfall reaches bead.json
    from dataclasses import replace

    short = measure_deposit(replace(dep, underdosed_length_mm=114.0, missing_volume_mm3=36.0), path)
    sat = short.to_dict()["pump_saturation"]
    assert sat["underdosed_length_mm"] == 114.0 and sat["missing_volume_mm3"] == 36.0
    assert sat["missing_fraction"] == pytest.approx(36.0 / (400.0 + 36.0))


# -- bad input ------------------------------------------------------------------------------------
def test_bad_input_is_refused_with_the_culprit_named():
    path = square()
    pts = along(path, uniform_s(0.0, 10.0))
    vol = np.full(len(pts), 0.1)
    with pytest.raises(InputError, match=r"points_mm of shape \(N, 3\), got \(100, 2\)"):
        measure_bead(pts[:, :2], vol, path)
    bad = vol.copy()
    bad[3] = -0.1
    with pytest.raises(InputError, match=r"volumes_mm3\[3\] = -0.1 is not > 0"):
        measure_bead(pts, bad, path)
    with pytest.raises(InputError, match=r"volumes_mm3 of shape \(100,\)"):
        measure_bead(pts, vol[:5], path)
    nan = pts.copy()
    nan[7, 1] = np.nan
    with pytest.raises(InputError, match=r"points_mm\[7\] is not finite"):
        measure_bead(nan, vol, path)
    dup = np.insert(path, 6, path[5], axis=0)
    with pytest.raises(InputError, match=r"glue_path_mm\[5\] and the next point coincide"):
        measure_bead(pts, vol, dup)
    with pytest.raises(InputError, match="glue_path_mm needs at least 3 rows"):
        measure_bead(pts, vol, path[:2])
    with pytest.raises(InputError, match=r"surface_normals\[0\] is zero or parallel"):
        measure_bead(pts, vol, path, surface_normals=np.tile([0.0, -1.0, 0.0], (len(path), 1)))
    with pytest.raises(InputError, match=r"inward of shape \(400, 3\)"):
        measure_bead(pts, vol, path, inward=np.zeros((3, 3)))
    with pytest.raises(InputError, match=r"missed_fraction must be in \[0, 1\]"):
        measure_bead(pts, vol, path, missed_fraction=1.5)
    with pytest.raises(LimitError, match=r"contact_angle_deg must be in \(0, 90\], got 120"):
        BeadModel(contact_angle_deg=120)
    with pytest.raises(LimitError, match="BeadModel.bin_mm must be > 0, got 0"):
        BeadModel(bin_mm=0)


# -- files ----------------------------------------------------------------------------------------
def test_bead_json_holds_the_summary_and_is_never_overwritten(tmp_path):
    path = square()
    s = uniform_s(0.0, 400.0)
    keep = (s < 100) | (s >= 104)
    rep = measure_bead(along(path, s[keep]), np.full(keep.sum(), 0.1), path, model=EXACT,
                       missed_fraction=0.02)
    out = rep.to_json(tmp_path / "bead.json")
    d = json.loads(out.read_text())
    assert d["coverage"] == pytest.approx(0.99) and d["gaps_count"] == 1
    assert d["longest_gap_mm"] == pytest.approx(4.0)
    assert d["glue_missed_fraction"] == 0.02
    for key in ("mean", "std", "min", "max"):
        assert d["width_mm"][key] == pytest.approx(rep.width_stats[key])
        assert d["offset_mm"][key] == pytest.approx(rep.offset_stats[key])
    assert d["model"]["contact_angle_deg"] == 90.0
    with pytest.raises(OutputExistsError):
        rep.to_json(tmp_path / "bead.json")
    rep.to_json(tmp_path / "bead.json", force=True)


def test_profile_plot_is_a_png(tmp_path):
    path = square()
    s = uniform_s(0.0, 400.0)
    keep = (s < 390) & (s >= 3)
    rep = measure_bead(along(path, s[keep]), np.full(keep.sum(), 0.1), path)
    out = plot_bead_profile(rep, tmp_path / "bead_profile.png")
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(OutputExistsError):
        plot_bead_profile(rep, out)


def test_top_view_png_shows_the_sole_and_the_glue(world, tmp_path):
    # the camera's projection is tested with World.render_top_view (tests/test_world.py)
    box = trimesh.creation.box((200.0, 100.0, 20.0))
    body = world.add_mesh(box.vertices, box.faces, position_mm=(810.0, 5.0, 10.0))
    pts = np.column_stack([np.linspace(720, 900, 500), np.zeros(500), np.full(500, 20.0)])
    out = render_bead_top_view(world, body, pts, tmp_path / "bead_top.png",
                               glue_path_mm=pts[::50], size_px=(400, 300))
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(OutputExistsError):
        render_bead_top_view(world, body, pts, out, size_px=(400, 300))


# -- the seam ------------------------------------------------------------------------------------
@pytest.mark.parametrize("seam_at", [0.0, 200.0, 395.0])
def test_the_seam_blob_is_its_own_metric_and_the_width_away_from_it_is_the_headline(seam_at):
    """A 4 mm bead with a 6 mm long stretch of three times the glue at the seam (wrapping
    round the path's start when the seam is there): the seam's excess volume is that extra
    glue, its extent that stretch, and the bead away from the seam is exactly 4 mm."""
    path = square()  # 400 mm
    s = uniform_s(0.0, 400.0)
    per_mm = EXACT.area_factor * 4.0 ** 2
    vol = np.full(len(s), per_mm / 10)
    blob = np.abs((s - seam_at + 200.0) % 400.0 - 200.0) < 3.0  # +-3 mm about the seam
    vol[blob] *= 3.0
    seam_point = along(path, np.array([seam_at]))[0] + [0.0, 0.0, 2.0]  # above it: projected
    rep = measure_bead(along(path, s), vol, path, model=EXACT, seam_point_mm=seam_point)
    assert rep.seam["s_mm"] == pytest.approx(seam_at, abs=1e-9)
    assert rep.seam["excess_volume_mm3"] == pytest.approx(2 * per_mm * 6.0, rel=1e-9)
    assert rep.seam["extent_mm"] == pytest.approx(6.0)
    assert (rep.seam["extent_start_mm"] - (seam_at - 3.0)) % 400.0 == pytest.approx(0.0, abs=1e-9)
    assert rep.seam["max_width_mm"] == pytest.approx(4.0 * math.sqrt(3.0), rel=1e-12)
    away = rep.away_stats
    assert away["mean"] == pytest.approx(4.0) and away["std"] == pytest.approx(0.0, abs=1e-12)
    assert away["range"] == pytest.approx(0.0, abs=1e-12) and away["p99"] == pytest.approx(4.0)
    # the all-bin statistics see the blob; bead.json's headline "width_mm" does not
    assert rep.width_stats["max_deviation"] > 2.5
    d = rep.to_dict()
    assert d["width_mm"] == away and d["width_all_bins_mm"] == rep.width_stats
    assert d["seam"]["extent_mm"] == pytest.approx(6.0)


def test_without_a_seam_the_statistics_are_over_every_bin_and_a_clean_seam_has_no_extent():
    path = circle()
    s = uniform_s(0.0, 2 * math.pi * 60.0 - 0.5)
    vol = np.full(len(s), 0.1) * (1 + 0.2 * np.sin(s / 20.0))  # a smoothly varying bead
    pts = along(path, s)
    plain = measure_bead(pts, vol, path)
    assert plain.seam is None and plain.away_stats["mean"] == pytest.approx(plain.width_stats["mean"])
    assert plain.away_stats["range"] == pytest.approx(plain.width_stats["max"] - plain.width_stats["min"])
    # a seam where the bead crosses its mean (s = 40 pi mm), its window clear of both extremes:
    # nothing there lies outside the away bead's 1-99 % band
    seam = measure_bead(pts, vol, path, seam_point_mm=path[1200])
    assert seam.seam["extent_mm"] == 0.0
    assert abs(seam.seam["excess_volume_mm3"]) < 0.05 * 0.1 * 10 * 60  # ~0 against 6 mm^3/60 mm
    with pytest.raises(LimitError, match="seam_window_mm must be in"):
        BeadModel(seam_window_mm=-1.0)
    with pytest.raises(InputError, match=r"Expected seam_point_mm of shape \(3,\)"):
        measure_bead(pts, vol, path, seam_point_mm=[0.0, 0.0])
