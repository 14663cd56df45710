"""Conveyor tracking: the belt's motion profile, the encoder's estimate, the window schedule,
and (slow) a tracked cycle against the same plan glued stop-and-go."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from cell.conveyor import ConveyorConfig
from cell.errors import InputError, LimitError
from cell.tracking import (
    EncoderModel,
    TrackingSettings,
    limit_tilt,
    max_belt_speed,
    path_span_mm,
    schedule,
)


# -- the belt's motion profile -------------------------------------------------------------------
def test_a_stop_decelerates_stands_and_accelerates_back():
    c = ConveyorConfig(speed_mm_s=100.0, accel_mm_s2=1000.0, stops=((1.0, 2.0),))
    t = np.array([0.0, 1.0, 1.05, 1.1, 2.0, 3.1, 3.15, 3.2, 4.2])
    np.testing.assert_allclose(c.travel_mm(t), [0, 100, 103.75, 105, 105, 105, 106.25, 110, 210])
    np.testing.assert_allclose(c.speed_at(t), [100, 100, 50, 0, 0, 0, 50, 100, 100])
    assert c.time_at(210.0) == pytest.approx(4.2)
    assert c.stop_loss_mm == pytest.approx(10.0)  # v^2 / a: 5 mm lost at each ramp


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 3.0), st.floats(0.0, 2.0)), max_size=3),
       st.floats(20.0, 300.0), st.floats(0.0, 20.0))
def test_travel_is_the_integral_of_the_speed_and_time_at_inverts_it(gaps, v, t0):
    stops, start = [], 0.0
    for gap, dwell in gaps:  # stops that do not overlap
        start += gap
        stops.append((start, dwell))
        start += dwell + 2 * v / 1000.0
    c = ConveyorConfig(speed_mm_s=v, stops=tuple(stops))
    t = np.linspace(0.0, start + 2.0, 4001)
    travel = c.travel_mm(t)
    v_mid = c.speed_at(0.5 * (t[1:] + t[:-1]))
    dt = t[1] - t[0]  # the midpoint rule is exact but for the interval holding a ramp's kink
    np.testing.assert_allclose(np.diff(travel), v_mid * dt, atol=1000.0 * dt * dt + 1e-9)
    assert np.all(np.diff(travel) >= -1e-12)
    x = float(travel[-1] * 0.7)
    assert c.travel_mm(np.array([0.0, c.time_at(x)]))[-1] == pytest.approx(x, abs=1e-6)
    # seen from t0 on, the belt travels what it travels after t0
    shifted = c.shifted(t0).travel_mm(t)
    np.testing.assert_allclose(shifted, c.travel_mm(t + t0) - c.travel_mm(np.array([t0]))[0],
                               atol=1e-6)


def test_stops_that_overlap_are_refused():
    with pytest.raises(InputError, match="before the previous stop ends"):
        ConveyorConfig(stops=((1.0, 1.0), (2.1, 1.0)))
    with pytest.raises(InputError, match="dwell_s >= 0"):
        ConveyorConfig(stops=((1.0, -1.0),))


# -- the encoder ---------------------------------------------------------------------------------
def _estimate(v=100.0, **kw):
    s = TrackingSettings(encoder_noise_mm=0.0, encoder_resolution_mm=0.0, **kw)
    tg = np.arange(-200, 2001) * 1e-3
    t = np.arange(0, 2001) * 1e-3
    est, speed = EncoderModel(s).estimate(t, tg, v * tg, np.random.default_rng(0))
    return t, est, speed


def test_feedforward_removes_the_latency_lag_on_a_steady_belt():
    t, est, speed = _estimate(latency_s=0.010)
    np.testing.assert_allclose(est, 100.0 * t, atol=1e-9)
    np.testing.assert_allclose(speed, 100.0, atol=1e-9)
    t, est, _ = _estimate(latency_s=0.010, feedforward=False)
    lag = 100.0 * t - est  # the latest reading: 10 ms old, plus up to one period
    assert lag.min() == pytest.approx(1.0, abs=1e-9) and lag.max() <= 1.1 + 1e-9


def test_encoder_noise_is_averaged_by_the_fit():
    s = TrackingSettings(encoder_noise_mm=0.05, encoder_resolution_mm=0.01)
    tg = np.arange(-200, 5001) * 1e-3
    t = np.arange(0, 5001) * 1e-3
    est, _ = EncoderModel(s).estimate(t, tg, 100.0 * tg, np.random.default_rng(1))
    err = est - 100.0 * t
    assert abs(err.mean()) < 0.01 and 0.005 < err.std() < 0.05  # below the readings' 0.05 mm


def test_the_encoder_needs_the_belt_history():
    s = TrackingSettings()
    with pytest.raises(InputError, match="history"):
        EncoderModel(s).estimate(np.array([0.0, 0.1]), np.array([0.0, 1.0]),
                                 np.array([0.0, 100.0]), np.random.default_rng(0))


# -- the window --------------------------------------------------------------------------------
def _loop(n=400, length=300.0, duration=6.0):
    u = np.linspace(0, 2 * np.pi, n)
    return length / 2 * np.cos(u + np.pi), np.linspace(0, duration, n)  # heel -> toe -> heel


def test_schedule_keeps_the_moving_path_in_the_window_and_centres_it():
    x, t = _loop()
    e0 = schedule(x, t, 100.0, (300.0, 1300.0), centre_mm=800.0)
    a, b = path_span_mm(x, t, 100.0)
    assert 300.0 <= e0 + a and e0 + b <= 1300.0
    assert 0.5 * (e0 + a + e0 + b) == pytest.approx(800.0)
    e_edge = schedule(x, t, 100.0, (300.0, 1300.0), centre_mm=1250.0)  # clipped to the window
    assert e_edge + b == pytest.approx(1300.0)


@settings(max_examples=30, deadline=None)
@given(st.floats(100.0, 2000.0), st.floats(1.0, 10.0))
def test_the_largest_belt_speed_just_fits(width, duration):
    x, t = _loop(duration=duration)
    v = max_belt_speed(x, t, (0.0, width))
    a, b = path_span_mm(x, t, v)
    if width < 300.0:
        assert v == 0.0
        return
    assert b - a <= width + 1e-6
    a2, b2 = path_span_mm(x, t, v + 0.1)
    assert b2 - a2 > width
    with pytest.raises(LimitError, match=f"largest feasible belt speed is {v:.1f}") as exc:
        schedule(x, t, v + 0.1, (0.0, width))
    assert exc.value.value == pytest.approx(v)


def test_tracking_settings_are_checked():
    with pytest.raises(LimitError, match="latency_s"):
        TrackingSettings(latency_s=-0.01)
    with pytest.raises(InputError, match="lo < hi"):
        TrackingSettings(window_mm=(900.0, 300.0))
    with pytest.raises(InputError, match="2 encoder readings"):
        TrackingSettings(velocity_window_s=0.001, encoder_rate_hz=1000.0)
    with pytest.raises(LimitError, match="max_tilt_deg"):
        TrackingSettings(max_tilt_deg=-1.0)


# -- the nozzle's tilt ---------------------------------------------------------------------------
def _knots(lean_deg, slope_deg, n=12):
    """Knots on a circle (counter-clockwise), each normal leaning ``lean_deg`` outward across
    the path, the path climbing at ``slope_deg``."""
    from cell.knots import Knots

    u = np.linspace(0, 2 * np.pi, n, endpoint=False)
    radial = np.column_stack([np.cos(u), np.sin(u), np.zeros(n)])
    along = np.column_stack([-np.sin(u), np.cos(u), np.zeros(n)])
    a, b = np.radians(slope_deg), np.radians(np.asarray(lean_deg, float) * np.ones(n))[:, None]
    tan = np.cos(a) * along + np.sin(a) * np.array([0.0, 0.0, 1.0])
    up = np.array([0.0, 0.0, 1.0]) - tan[:, 2:3] * tan
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    return Knots(100 * radial, tan, np.cos(b) * up + np.sin(b) * radial)


@settings(max_examples=40, deadline=None)
@given(st.lists(st.floats(-80.0, 80.0), min_size=12, max_size=12), st.floats(-30.0, 30.0),
       st.floats(0.0, 60.0))
def test_limit_tilt_caps_the_lean_across_the_path_and_keeps_the_rest(lean, slope, cap):
    assume(np.all(np.abs(np.abs(lean) - cap) > 1e-6))  # not on the cap, to rounding
    k = _knots(lean, slope)
    out, n = limit_tilt(k, cap)
    up = np.array([0.0, 0.0, 1.0]) - k.tangents[:, 2:3] * k.tangents  # the vertical across
    up /= np.linalg.norm(up, axis=1, keepdims=True)
    outward = np.cross(k.tangents, up)
    lean_out = np.degrees(np.arctan2(np.einsum("ij,ij->i", out.normals, outward),
                                     np.einsum("ij,ij->i", out.normals, up)))
    big = np.abs(lean) > cap + 1e-6
    assert n == big.sum()
    np.testing.assert_allclose(np.abs(lean_out[big]), cap, atol=1e-6)
    np.testing.assert_allclose(out.normals[~big], k.normals[~big], atol=1e-12)
    # frames stay frames: unit normals orthogonal to the unchanged tangents and positions
    np.testing.assert_allclose(np.einsum("ij,ij->i", out.normals, out.tangents), 0, atol=1e-9)
    np.testing.assert_allclose(out.tangents, k.tangents)
    np.testing.assert_allclose(out.positions, k.positions)
    assert np.all(lean_out[big] * np.asarray(lean)[big] >= -1e-9)  # toward vertical, not past


def test_limit_tilt_leaves_flat_knots_alone():
    k = _knots(10.0, 5.0)
    out, n = limit_tilt(k, 15.0)
    assert n == 0 and out is k


# -- a tracked cycle -----------------------------------------------------------------------------
VIDEO = dict(fps=5.0, size_px=(480, 300))
"""The tests' video: a third of the pixels and frames of the default, the same camera."""


@pytest.fixture(scope="module")
def cycles(tmp_path_factory):
    """The default cycle stop-and-go ("stop"), tracked at 100 mm/s with 10 ms latency ("track",
    and its "video" and "gif"), and tracked without the feed-forward ("lag"); each simulated on first use
    (under pytest-xdist, a worker makes only what its own tests read)."""
    import dataclasses

    from cell.cellrun import RunSettings, simulate
    from cell.video import write_cycle_video
    from cell.world import World

    base = RunSettings()
    runs = {"stop": base, "track": dataclasses.replace(base, mode="tracking"),
            "lag": dataclasses.replace(base, mode="tracking",
                                       tracking=TrackingSettings(feedforward=False))}
    out: dict = {}

    def get(name):
        if name not in out:
            key = "track" if name in ("video", "gif") else name
            with World() as w:
                out[key] = simulate(runs[key], w)
                if key == "track":  # rendered in the cycle's own world
                    folder = tmp_path_factory.mktemp("video")
                    out["gif"] = write_cycle_video(w, out[key], folder / "cycle.gif",
                                                   size_px=(160, 100), max_frames=6, hold_s=0.0)
                    if _has_ffmpeg():
                        out["video"] = write_cycle_video(w, out[key], folder / "cycle.mp4",
                                                         **VIDEO)
        return out.get(name)

    return get


def _has_ffmpeg() -> bool:
    try:
        import imageio_ffmpeg  # noqa: F401
    except ImportError:
        return False
    return True


@pytest.mark.slow
def test_tracking_at_100_mm_s_meets_the_target(cycles):
    stop, track = cycles("stop"), cycles("track")
    assert track.settings.conveyor.speed_mm_s == 100.0 and track.settings.tracking.latency_s == 0.01
    s, t = stop.summary, track.summary
    ts = track.stages["tracking"]
    print(f"\ntracking target (belt 100 mm/s, latency 10 ms): coverage {t['coverage']:.4f}, "
          f"mean |offset| {ts['offset_abs_mean_mm']:.4f} mm (signed {t['offset_mean_mm']:.4f}), "
          f"width std {t['width_std_mm']:.4f} mm vs stop-and-go {s['width_std_mm']:.4f} mm "
          f"({t['width_std_mm'] / s['width_std_mm'] - 1:+.1%}); belt travel "
          f"{ts['belt_travel_mm']:.0f} mm, encoder error mean {ts['encoder_error_mean_mm']:.3f} mm")
    assert t["coverage"] >= 0.95
    assert ts["offset_abs_mean_mm"] <= 0.3 and abs(t["offset_mean_mm"]) <= 0.3
    assert abs(t["width_std_mm"] / s["width_std_mm"] - 1) <= 0.2
    assert t["glue_missed_fraction"] < 1e-3
    # the sole really rode the belt during the cycle: its glue landed along 0.6 m of world x
    assert np.ptp(track.deposit.points_mm[:, 0]) > 500.0
    assert np.ptp(stop.deposit.points_mm[:, 0]) < 300.0
    # the same plan: the belt-frame path is the stop-and-go one; the default sole is flat
    # enough that the nozzle's tilt was nowhere limited
    assert track.trajectory.duration == pytest.approx(stop.trajectory.duration)
    assert ts["tilt_limited_knots"] == 0 and not track.warnings


@pytest.mark.slow
def test_without_feedforward_the_bead_lags_by_the_latency(cycles):
    lag, track = cycles("lag").stages["tracking"], cycles("track").stages["tracking"]
    assert lag["encoder_error_mean_mm"] == pytest.approx(1.0, abs=0.15)  # 100 mm/s x 10 ms
    assert track["encoder_error_mean_mm"] < 0.1
    assert lag["offset_abs_mean_mm"] > 2 * track["offset_abs_mean_mm"]


def _glue_px(frame: np.ndarray) -> np.ndarray:
    """(H, W) bool: the glue's magenta (red and blue well above green; shading and the MP4's
    chroma keep the hue, not the exact colour)."""
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    return (r > 120) & (b > 90) & (g < 0.6 * np.minimum(r, b))


@pytest.mark.slow
def test_the_cycle_video_shows_the_glue_landing_on_the_moving_sole(cycles):
    if cycles("video") is None:
        pytest.skip("imageio-ffmpeg is not installed (pip install 'solecell[video]')")
    import imageio.v3 as iio
    from scipy.ndimage import binary_dilation

    frames = iio.imread(cycles("video"))
    track = cycles("track")
    n = int(np.ceil(track.joints.duration * VIDEO["fps"])) + 1  # then 1 s on the last frame
    assert frames.shape == (n + 5, 300, 480, 3)
    glue = np.array([_glue_px(f).sum() for f in frames[:n]])
    # none before the valve opens, a bead ~2 px wide along the whole rim at the end, drawn as it
    # lands: a quarter of it after a quarter of the cycle, more than half at three quarters
    # (the tool hides some of it on its way round)
    assert glue[0] == 0 and glue[-1] > 1500
    assert 0.1 < glue[n // 4] / glue[-1] < 0.5 and 0.35 < glue[3 * n // 4] / glue[-1] < 0.9
    # a loop around the picture's middle, as wide as three quarters of it (the sole's length)
    ys, xs = np.nonzero(_glue_px(frames[n - 1]))
    assert 0.6 * 480 < np.ptp(xs) < 0.95 * 480
    assert abs(xs.mean() - 240) < 40 and abs(ys.mean() - 150) < 40
    # the camera rides with the sole (it travels 0.6 m): its top fills the middle throughout;
    # the glue rides with it too: on its rim, not left where it landed in the world
    for f in frames[[0, n // 4, n // 2, 3 * n // 4, n - 1]]:
        sole, glue = _sole_px(f), _glue_px(f)
        ys, xs = np.nonzero(sole)
        assert len(xs) > 0.12 * 480 * 300 and abs(xs.mean() - 240) < 50
        on = binary_dilation(sole, iterations=4) & glue
        assert on.sum() >= 0.95 * glue.sum()


def test_a_video_format_that_cannot_be_written_is_refused_before_anything_runs():
    from cell.video import check_video

    with pytest.raises(InputError, match="one of mp4, gif, got 'avi'"):
        check_video("avi")


@pytest.mark.slow
def test_the_cycle_gif_is_written_too(cycles):
    import imageio.v3 as iio

    frames = iio.imread(cycles("gif"))
    assert frames.shape[:3] == (6, 100, 160)  # max_frames caps a 7 s cycle; no hold
    glue = [_glue_px(f[..., :3]).sum() for f in frames]  # a GIF's palette keeps the magenta
    assert glue[0] == 0 and glue[-1] > 100


def _sole_px(frame: np.ndarray) -> np.ndarray:
    """(H, W) bool: the sole's beige (the belt is black, the arm blue and grey, the sky white)."""
    r, g, b = (frame[..., i].astype(int) for i in range(3))
    return (r > 90) & (r - b > 12) & (r - b < 90) & (g > 0.8 * r)


def _joint_speed_needed(settings, traj, knots, moving=None) -> float:
    """Peak joint speed / limit of a cycle's IK at its planned timing, without re-timing it:
    the nozzle frames as :func:`cell.cellrun.stage_ik_tracking` builds them, the TCP at rest at
    the station or, with ``moving`` (a :class:`cell.tracking.BeltTrajectory`), riding the belt."""
    from cell.cellrun import _arm_and_frames
    from cell.ik import solve_ik
    from cell.toolframes import offset_along_tool, path_arc_length
    from cell.world import World

    if moving is None:
        t = traj.times(settings.rate_hz)
        u, pos = traj.law.param(t)[0], traj.sample(t)[0]
    else:
        t = moving.times(settings.rate_hz)
        u = traj.law.param(np.clip(t - moving.motion.sync_s, 0.0, traj.duration))[0]
        pos = moving.sample(t)[0]
    with World() as w:
        arm, frames, _ = _arm_and_frames(w, settings, traj, knots, (), None)
        rot = frames(path_arc_length(traj.spline, u))
        tcp = offset_along_tool(pos, rot, settings.standoff_mm)
        return solve_ik(arm, tcp, rot, t_s=t, slow_down=False).velocity_ratio


@pytest.mark.slow
def test_a_cupped_sole_is_tracked_within_the_joint_limits_once_its_tilt_is_limited():
    """The line's failure (seed 0, part 3): a cupped EU 46 sole's glue path runs on the lip's
    inner slope, ~42 deg off vertical; a nozzle normal to it needs the joints faster than their
    limits at the station and far more on the belt, where the cycle cannot be slowed down. The
    nozzle's lean capped at 20 deg (``joints.max_tilt_deg``) brings it within them; tracking's
    cap across the path (``tracking.max_tilt_deg``, 15 deg) leaves the belt a margin."""
    import dataclasses

    from cell.cellrun import RunSettings, stage_plan
    from cell.knots import resample_knots
    from cell.rim import Rim
    from cell.sole import SoleSpec, make_sole
    from cell.tracking import plan_tracking

    sole = make_sole(SoleSpec(size_eu=46, cup_height_mm=3.8, cup_width_mm=6.0), margin_mm=3.0)
    assert np.degrees(np.arccos(sole.glue_normal[:, 2])).min() > 35  # on the lip's slope
    s = RunSettings(mode="tracking")
    at = np.array([s.layout.station_x_mm, 0.0, 0.0])  # the true glue path at the station
    knots = resample_knots(Rim(sole.glue_path + at, sole.glue_normal,
                               np.ones(len(sole.glue_path), bool), margin_mm=3.0), s.n_knots)
    traj = stage_plan(s, knots.positions)
    # the nozzle normal to the surface (both caps off), #10's cap of the nozzle's lean (20 deg
    # from vertical, any direction, all modes) and tracking's own (15 deg across the path)
    need = {}
    for joints_cap, track_cap in ((90.0, 90.0), (20.0, 90.0), (20.0, 15.0)):
        run = dataclasses.replace(s, joints=dataclasses.replace(s.joints, max_tilt_deg=joints_cap),
                                  tracking=TrackingSettings(max_tilt_deg=track_cap))
        cyc = plan_tracking(run, traj, s.layout.station_x_mm, knots, rng=np.random.default_rng(0))
        assert cyc.tilt_limited == (knots.n if track_cap < 90 else 0)
        need["station", joints_cap] = _joint_speed_needed(run, traj, knots)  # stop-and-go
        need[joints_cap, track_cap] = _joint_speed_needed(cyc.settings, traj, cyc.knots,
                                                          cyc.trajectory)
    print("\ncupped EU 46 sole, joint speed needed / limits: " + ", ".join(
        f"{k}: {v:.2f}" for k, v in need.items()))
    # the nozzle normal to the lip: faster than the limits at the station, far more on the belt
    assert need["station", 90.0] > 1.0 and need[90.0, 90.0] > 2 * need["station", 90.0]
    assert need[20.0, 90.0] < 0.95  # the lean capped in every mode: within the limits
    assert need[20.0, 15.0] < 0.7 * need[20.0, 90.0]  # tracking's own cap: the belt's margin


@pytest.mark.slow
def test_a_belt_too_fast_for_the_window_stops_before_execution():
    import dataclasses

    from cell.cellrun import RunSettings, simulate
    from cell.world import World

    s = dataclasses.replace(RunSettings(), mode="tracking",
                            conveyor=ConveyorConfig(speed_mm_s=400.0))
    with World() as w, pytest.raises(LimitError, match="largest feasible belt speed") as exc:
        simulate(s, w)
    assert exc.value.stage == "ik" and 50.0 < exc.value.value < 400.0
