"""Conveyor tracking: the belt's motion profile, the encoder's estimate, the window schedule,
and (slow) a tracked cycle against the same plan glued stop-and-go."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from cell.conveyor import ConveyorConfig
from cell.errors import InputError, LimitError
from cell.tracking import EncoderModel, TrackingSettings, max_belt_speed, path_span_mm, schedule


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


# -- a tracked cycle -----------------------------------------------------------------------------
@pytest.fixture(scope="module")
def cycles():
    """The default cycle stop-and-go, tracked at 100 mm/s with 10 ms latency, and tracked
    without the feed-forward."""
    import dataclasses

    from cell.cellrun import RunSettings, simulate
    from cell.world import World

    base = RunSettings()
    out = {}
    for name, s in (("stop", base), ("track", dataclasses.replace(base, mode="tracking")),
                    ("lag", dataclasses.replace(base, mode="tracking", tracking=TrackingSettings(
                        feedforward=False)))):
        with World() as w:
            out[name] = simulate(s, w)
    return out


@pytest.mark.slow
def test_tracking_at_100_mm_s_meets_the_target(cycles):
    stop, track = cycles["stop"], cycles["track"]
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
    # the same plan: the belt-frame path is the stop-and-go one
    assert track.trajectory.duration == pytest.approx(stop.trajectory.duration)


@pytest.mark.slow
def test_without_feedforward_the_bead_lags_by_the_latency(cycles):
    lag, track = cycles["lag"].stages["tracking"], cycles["track"].stages["tracking"]
    assert lag["encoder_error_mean_mm"] == pytest.approx(1.0, abs=0.15)  # 100 mm/s x 10 ms
    assert track["encoder_error_mean_mm"] < 0.1
    assert lag["offset_abs_mean_mm"] > 2 * track["offset_abs_mean_mm"]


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
