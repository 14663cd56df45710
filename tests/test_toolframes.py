"""Nozzle frames from knot frames: tilt, lead, interpolation between knots, stand-off."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from robot_cases import rim_loop

from cell.errors import InputError
from cell.toolframes import (
    NozzleFrames,
    knot_frames,
    nozzle_down,
    offset_along_tool,
    path_arc_length,
    smooth_along,
    tool_rotations,
)

unit = st.tuples(*[st.floats(-1, 1)] * 3).map(np.array).filter(lambda v: np.linalg.norm(v) > 0.2)


@settings(max_examples=60, deadline=None)
@given(normal=unit, tangent=unit, tilt=st.floats(-60, 60), lead=st.floats(-60, 60))
def test_tool_frame_tilt_and_lead_follow_the_knot_frame(normal, tangent, tilt, lead):
    n = normal / np.linalg.norm(normal)
    t = tangent - (tangent @ n) * n
    assume(np.linalg.norm(t) > 0.2)
    t /= np.linalg.norm(t)
    r = tool_rotations(n[None], tangent[None], [0.0], tilt_deg=tilt, lead_deg=lead)[0]
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)
    assert np.linalg.det(r) == pytest.approx(1.0)
    z, inward = r[:, 2], np.cross(n, t)
    tr, ld = np.radians(tilt), np.radians(lead)
    assert z @ inward == pytest.approx(np.sin(tr), abs=1e-9)
    assert z @ t == pytest.approx(np.sin(ld) * np.cos(tr), abs=1e-9)
    assert -z @ n == pytest.approx(np.cos(tr) * np.cos(ld), abs=1e-9)


def test_tool_rotations_interpolate_between_knots_and_wrap():
    pts, tan, nrm = rim_loop(n=8)
    knots = tool_rotations(nrm, tan, np.arange(8.0), tilt_deg=20)
    np.testing.assert_allclose(knots[:, :, 2] @ [0, 0, 1], -np.cos(np.radians(20)), atol=1e-12)
    # at phase 8 (the closed loop's end) the frame is knot 0's; halfway, halfway in angle
    np.testing.assert_allclose(tool_rotations(nrm, tan, [8.0], tilt_deg=20)[0], knots[0],
                               atol=1e-12)
    mid = tool_rotations(nrm, tan, [7.5], tilt_deg=20)[0]
    ang = [np.degrees(np.arccos(np.clip((np.trace(mid.T @ k) - 1) / 2, -1, 1)))
           for k in (knots[7], knots[0])]
    assert ang[0] == pytest.approx(ang[1], abs=1e-6) and ang[0] > 1
    with pytest.raises(InputError, match=r"phase must be finite and in \[0, 8\]"):
        tool_rotations(nrm, tan, [8.5])
    with pytest.raises(InputError, match="tangent 3 is zero or parallel"):
        tool_rotations(nrm, np.where(np.arange(8)[:, None] == 3, nrm, tan), [0.0])


def test_offset_along_tool_backs_off_along_the_nozzle_axis():
    pts, tan, nrm = rim_loop(n=8)
    down = offset_along_tool(pts, nozzle_down(8), 5.0)
    np.testing.assert_allclose(down - pts, np.tile([0.0, 0.0, 5.0], (8, 1)), atol=1e-12)
    tilted = tool_rotations(nrm, tan, np.arange(8.0), tilt_deg=30)
    back = offset_along_tool(pts, tilted, 5.0)
    np.testing.assert_allclose(np.linalg.norm(back - pts, axis=1), 5.0, atol=1e-12)
    np.testing.assert_allclose(back[:, 2] - pts[:, 2], 5.0 * np.cos(np.radians(30)), atol=1e-12)
    with pytest.raises(InputError, match=r"rotations\[2\] is not a proper rotation"):
        offset_along_tool(pts, np.where(np.arange(8)[:, None, None] == 2, 2 * tilted, tilted), 1)


# -- the C2 nozzle frames ------------------------------------------------------------------------
def _angle_deg(a, b):
    return np.degrees(np.arccos(np.clip((np.trace(a.T @ b) - 1) / 2, -1, 1)))


def _loop_frames(n=12, wobble_deg=8.0, seed=0):
    """Knot frames on a closed loop: normals tilting by up to ``wobble_deg`` at random."""
    pts, tan, nrm = rim_loop(n=n)
    rng = np.random.default_rng(seed)
    tilt = np.radians(rng.uniform(-wobble_deg, wobble_deg, (n, 2)))
    nrm = nrm + np.column_stack([np.sin(tilt), np.zeros(n)])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(pts, axis=0), axis=1))])
    loop = s[-1] + np.linalg.norm(pts[0] - pts[-1])
    return knot_frames(nrm, tan, tilt_deg=15.0), s, loop, (nrm, tan)


def _rates(frames, s, h=1e-3):
    """Angular velocity (world frame, rad per mm) of the frames at arc lengths s, by central
    differences."""
    from scipy.spatial.transform import Rotation

    rp, rm = Rotation.from_matrix(frames(s + h)), Rotation.from_matrix(frames(s - h))
    return (rp * rm.inv()).as_rotvec() / (2 * h)


def test_knot_frames_are_the_slerp_at_the_knots():
    pts, tan, nrm = rim_loop(n=8)
    np.testing.assert_allclose(knot_frames(nrm, tan, tilt_deg=20, lead_deg=-5),
                               tool_rotations(nrm, tan, np.arange(8.0), tilt_deg=20, lead_deg=-5),
                               atol=1e-12)


def test_nozzle_frames_pass_the_knots_and_close_the_loop_smoothly():
    keys, s, loop, (nrm, tan) = _loop_frames()
    frames = NozzleFrames(s, keys, loop)
    np.testing.assert_allclose(frames(s), keys, atol=1e-9)
    np.testing.assert_allclose(frames(s + loop), keys, atol=1e-9)  # the loop wraps
    # angular velocity and acceleration are continuous at every knot and across the seam
    eps = 1e-4
    for sk in np.append(s, s[0] + loop):
        before, after = _rates(frames, np.array([sk - eps])), _rates(frames, np.array([sk + eps]))
        assert np.linalg.norm(after - before) < 1e-5
    acc = np.diff(_rates(frames, np.linspace(0, loop, 4001)), axis=0) / (loop / 4000)
    jump = np.abs(np.diff(acc, axis=0)).max()
    assert jump < 5e-5, jump  # no step in the angular acceleration anywhere
    # the knot-to-knot slerp steps its angular velocity at every knot, by 1000x more
    def slerp(x):
        return tool_rotations(nrm, tan, np.interp(x, np.append(s, loop), np.arange(13.0)),
                              tilt_deg=15.0)

    steps = [np.linalg.norm(_rates(f, np.array([s[4] + eps])) - _rates(f, np.array([s[4] - eps])))
             for f in (slerp, frames)]
    assert steps[0] > 1e3 * steps[1] and steps[0] > 5e-4


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 10_000), n=st.integers(20, 60), wobble=st.floats(0.0, 10.0))
def test_nozzle_frames_interpolate_any_loop(seed, n, wobble):
    keys, s, loop, (nrm, tan) = _loop_frames(n, wobble, seed)
    frames = NozzleFrames(s, keys, loop)
    np.testing.assert_allclose(frames(s), keys, atol=1e-8)
    # half-way between knots the spline stays near the geodesic between them: within the
    # largest turn between neighbouring knots close by of the slerp's midpoint
    mid = frames(0.5 * (s + np.append(s[1:], loop)))
    geodesic = tool_rotations(nrm, tan, np.arange(n) + 0.5, tilt_deg=15.0)
    turn = np.array([_angle_deg(a, b) for a, b in zip(keys, np.roll(keys, -1, axis=0), strict=True)])
    near = np.max([np.roll(turn, k) for k in range(-3, 4)], axis=0)
    for m, g, bound in zip(mid, geodesic, near, strict=True):
        assert _angle_deg(m, g) <= bound + 0.25


def test_smoothing_averages_scatter_and_keeps_a_steady_field():
    n = 200
    s = np.arange(n) * 3.0
    rng = np.random.default_rng(1)
    steady = np.tile([0.0, 0.6, 0.8], (n, 1))
    np.testing.assert_allclose(smooth_along(steady, s, 8.0, loop_mm=n * 3.0), steady, atol=1e-12)
    noisy = steady + rng.normal(0, 0.02, (n, 3))
    noisy /= np.linalg.norm(noisy, axis=1, keepdims=True)
    smooth = smooth_along(noisy, s, 8.0, loop_mm=n * 3.0)
    err_raw = np.degrees(np.arccos(np.clip(noisy @ steady[0], -1, 1))).mean()
    err_smooth = np.degrees(np.arccos(np.clip(smooth @ steady[0], -1, 1))).mean()
    assert err_smooth < 0.5 * err_raw  # ~sqrt(8 mm * sqrt(2 pi) / 3 mm) = 2.3x less scatter
    # a loop's average wraps: the first knot sees the last ones
    flip = steady.copy()
    flip[-3:] = [0.0, -0.6, 0.8]
    assert smooth_along(flip, s, 3.0, loop_mm=n * 3.0)[0, 1] < smooth_along(flip, s, 3.0)[0, 1]
    np.testing.assert_allclose(smooth_along(noisy, s, 0.0), noisy, atol=1e-12)
    with pytest.raises(InputError, match="s_mm must increase"):
        smooth_along(noisy, s[::-1], 8.0)
    with pytest.raises(InputError, match="averages to zero"):
        smooth_along(np.array([[0, 0, 1.0], [0, 0, -1.0]]), [0.0, 1.0], 1e6)


def test_path_arc_length_runs_along_the_spline():
    from cell.spline import CatmullRom

    pts, _, _ = rim_loop(n=20)
    sp = CatmullRom.through(pts, 1.0, periodic=True)
    ends = path_arc_length(sp, sp.params)
    np.testing.assert_allclose(np.diff(ends), sp.arc_length(), rtol=1e-9)
    u = np.linspace(0, sp.params[-1], 20001)
    chord = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(sp(u), axis=0), axis=1))])
    np.testing.assert_allclose(path_arc_length(sp, u), chord, atol=1e-3)


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), cap=st.floats(0.0, 90.0))
def test_cap_tilt_leans_steep_normals_back_in_their_vertical_plane(seed, cap):
    from cell.toolframes import cap_tilt

    rng = np.random.default_rng(seed)
    n = rng.normal(size=(50, 3))
    n[:, 2] = np.abs(n[:, 2]) + 1e-3  # upward normals, as a sole's top surface has
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    out = cap_tilt(n, cap)
    assert np.allclose(np.linalg.norm(out, axis=1), 1.0)
    tilt = np.degrees(np.arccos(np.clip(out[:, 2], -1, 1)))
    assert tilt.max() <= cap + 1e-6
    under = np.degrees(np.arccos(n[:, 2])) <= cap
    assert np.allclose(out[under], n[under], rtol=0, atol=1e-12)  # within the cap: untouched
    # leaned back toward +z in its own vertical plane: the horizontal direction is kept
    h_in, h_out = n[~under, :2], out[~under, :2]
    if cap > 1e-3:
        cross = h_in[:, 0] * h_out[:, 1] - h_in[:, 1] * h_out[:, 0]
        assert np.allclose(cross, 0.0, atol=1e-9) and np.all(np.sum(h_in * h_out, axis=1) > 0)
        assert np.allclose(tilt[~under], cap)


def test_cap_tilt_refuses_a_cap_outside_0_90():
    from cell.toolframes import cap_tilt

    with pytest.raises(InputError, match="max_tilt_deg"):
        cap_tilt(np.array([[0.0, 0.0, 1.0]]), 120.0)
