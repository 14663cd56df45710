"""plan() and Trajectory: knots, continuity, limits, timing laws, closed loops, bad input."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from planner_cases import TASK1, TASK2, random_knots, rim

from cell import KnotError, LimitError
from cell.errors import InputError
from cell.planner import plan
from cell.spline import CatmullRom
from cell.timing import Limits, uniform_scale_factor

LAWS = ["uniform-scale", "time-optimal", "constant-speed"]


def dense_times(traj, per_interval=24):
    """Times densely covering every piece of the law (knot segments or phase-plane intervals)."""
    grid = traj.knot_times if not hasattr(traj.law, "t") else traj.law.t
    frac = np.linspace(0.0, 1.0, per_interval + 1)
    return np.unique((grid[:-1, None] + np.diff(grid)[:, None] * frac).ravel())


def norms(q, per_axis=False):
    return np.abs(q).max(axis=1) if per_axis else np.linalg.norm(q, axis=1)


knot_sets = st.builds(random_knots, seed=st.integers(0, 2**31), n=st.integers(2, 300),
                      scale=st.floats(0.01, 1000.0),
                      kind=st.sampled_from(["walk", "collinear", "hairpin", "planar", "spiky"]))


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(knots=knot_sets, beta=st.sampled_from([0.0, 0.5, 1.0]), timing=st.sampled_from(LAWS),
       per_axis=st.booleans())
def test_properties_on_random_knots(knots, beta, timing, per_axis):
    scale = np.ptp(knots, axis=0).max()
    v_max, a_max = 10.0 * scale, 40.0 * scale
    traj = plan(knots, beta=beta, v_max=v_max, a_max=a_max, timing=timing, per_axis=per_axis,
                speed=0.5 * v_max if timing == "constant-speed" else None)
    # passes every knot at its knot time
    pos, vel, _ = traj.sample(traj.knot_times)
    assert np.abs(pos - knots).max() <= 1e-9 * scale
    # zero velocity at both ends
    assert np.abs(vel[[0, -1]]).max() <= 1e-9 * v_max
    # limits hold under dense sampling, and are never exceeded
    t = dense_times(traj)
    _, v, a = traj.sample(t)
    v_lim = 0.5 * v_max if timing == "constant-speed" else v_max
    assert norms(v, per_axis).max() <= v_lim * (1 + 1e-9)
    assert norms(a, per_axis).max() <= a_max * (1 + 1e-9)
    if timing == "uniform-scale":
        # the binding limit is reached: its exact maximum equals the limit
        ratio = max(traj.max_speed() / v_max, traj.max_acceleration() / a_max)
        assert ratio >= 1 - 1e-6
        # the time-optimal law is never slower
        fast = plan(knots, beta=beta, v_max=v_max, a_max=a_max, timing="time-optimal",
                    per_axis=per_axis)
        assert fast.duration <= traj.duration * (1 + 1e-9)


@settings(max_examples=25, deadline=None)
@given(knots=knot_sets, beta=st.sampled_from([0.0, 0.5, 1.0]), timing=st.sampled_from(LAWS))
def test_analytic_derivatives_match_finite_differences(knots, beta, timing):
    scale = np.ptp(knots, axis=0).max()
    traj = plan(knots, beta=beta, v_max=10 * scale, a_max=40 * scale, timing=timing)
    # interior points of each piece, away from knots where the acceleration jumps
    grid = getattr(traj.law, "t", traj.knot_times)
    t = 0.5 * (grid[:-1] + grid[1:])
    dt = (1e-3 * np.diff(grid))[:, None]  # central differences inside each piece
    p_m, v_m, _ = traj.sample(t - dt[:, 0])
    p_p, v_p, _ = traj.sample(t + dt[:, 0])
    _, v, a = traj.sample(t)
    vs, as_ = np.abs(v).max(), np.abs(a).max()
    # truncation error O(dt^2) plus rounding error O(eps |value| / dt)
    assert np.all(np.abs((p_p - p_m) / (2 * dt) - v) <= 1e-5 * vs + 1e-13 * scale / dt)
    assert np.all(np.abs((v_p - v_m) / (2 * dt) - a) <= 1e-4 * as_ + 1e-13 * vs / dt)


@settings(max_examples=30, deadline=None)
@given(knots=knot_sets, beta=st.sampled_from([0.0, 0.5, 1.0]))
def test_velocity_is_continuous_at_knots(knots, beta):
    scale = np.ptp(knots, axis=0).max()
    traj = plan(knots, beta=beta, v_max=10 * scale, a_max=40 * scale)
    sp = traj.spline
    c, h = sp.coeffs, np.diff(sp.params)
    left = c[:-1, 1] + h[:-1, None] * (2 * c[:-1, 2] + 3 * h[:-1, None] * c[:-1, 3])
    np.testing.assert_allclose(left, c[1:, 1], atol=1e-9 * np.abs(c[:, 1]).max() + 1e-300)


def test_task1_is_the_same_for_every_beta_task2_is_not():
    # Table 1 task 1 has equal segment lengths: the knot times differ only by a constant factor
    t1 = [plan(TASK1, beta=b, v_max=1000, a_max=2000) for b in (0, 0.5, 1)]
    t = np.linspace(0, t1[0].duration, 501)
    for other in t1[1:]:
        assert other.duration == pytest.approx(t1[0].duration, rel=1e-12)
        np.testing.assert_allclose(other.sample(t)[0], t1[0].sample(t)[0], atol=1e-9)
    t2 = [plan(TASK2, beta=b, v_max=1000, a_max=2000) for b in (0, 0.5, 1)]
    assert np.ptp([tr.duration for tr in t2]) > 0.1
    assert np.abs(t2[0].sample(t)[0] - t2[2].sample(t)[0]).max() > 10


def test_chordal_gives_the_most_uniform_speed_on_task2():
    cv = []
    for b in (0.0, 0.5, 1.0):
        tr = plan(TASK2, beta=b, v_max=1000, a_max=2000)
        _, v, _ = tr.sample(np.linspace(0.1, 0.9, 801) * tr.duration)
        s = np.linalg.norm(v, axis=1)
        cv.append(s.std() / s.mean())
    assert cv[2] < cv[1] < cv[0]


def test_erratum_printed_eq10_violates_the_acceleration_limit():
    """Table 1 task #2, beta = 0, Table 3 case 2 (1000 mm/s, 3000 mm/s^2)."""
    sp = CatmullRom.through(TASK2, 0.0)
    lim = Limits(1000.0, 3000.0)
    k_printed, _, _ = uniform_scale_factor(sp, lim, printed=True)
    a_printed = sp.max_acceleration_per_segment().max() / k_printed**2
    assert a_printed == pytest.approx(7424, rel=1e-3)  # "about 7400 mm/s^2"
    assert a_printed > 2.4 * lim.a_max
    traj = plan(TASK2, beta=0.0, v_max=1000, a_max=3000)
    assert traj.max_acceleration() == pytest.approx(3000.0, rel=1e-12)
    _, _, a = traj.sample(np.linspace(0, traj.duration, 100001))
    assert np.linalg.norm(a, axis=1).max() <= 3000 * (1 + 1e-9)


def test_time_scaling_table3_case3_is_speed_bound():
    tr = plan(TASK2, beta=0.0, v_max=300, a_max=3000)
    assert tr.max_speed() == pytest.approx(300.0, rel=1e-12)
    assert tr.max_acceleration() < 3000


@pytest.mark.parametrize("beta", [0.0, 0.5, 1.0])
def test_time_optimal_matches_toppra_on_box_limits(beta):
    toppra = pytest.importorskip("toppra")
    import toppra.algorithm as algo
    import toppra.constraint as constraint

    traj = plan(TASK2, beta=beta, v_max=1000, a_max=2000, timing="time-optimal", per_axis=True)
    sp = traj.spline

    class Path(toppra.interpolator.AbstractGeometricPath):
        dof = 3
        path_interval = np.array([sp.params[0], sp.params[-1]])
        waypoints = None

        def __call__(self, u, order=0):
            return sp.evaluate(np.atleast_1d(u), order=order)[order]

    lim = lambda x: np.array([[-x, x]] * 3, float)  # noqa: E731
    inst = algo.TOPPRA([constraint.JointVelocityConstraint(lim(1000.0)),
                        constraint.JointAccelerationConstraint(
                            lim(2000.0), discretization_scheme=constraint.DiscretizationType.Interpolation)],
                       Path(),
                       # toppra's QP fails on the chordal path with finer grids; 1001 points work for all
                       gridpoints=np.linspace(sp.params[0], sp.params[-1], 1001),
                       parametrizer="ParametrizeConstAccel")
    ref = inst.compute_trajectory()
    assert traj.duration == pytest.approx(ref.duration, rel=0.03)
    _, _, a = traj.sample(dense_times(traj))
    assert np.abs(a).max() <= 2000 * (1 + 1e-9)


def test_constant_speed_cruises_within_one_percent():
    loop = rim(169)
    traj = plan(loop, beta=1.0, v_max=500, a_max=2000, timing="constant-speed", speed=100,
                closed="periodic")
    t = np.linspace(0, traj.duration, 20001)
    _, v, a = traj.sample(t)
    s = np.linalg.norm(v, axis=1)
    cruise = (t > 0.1) & (t < traj.duration - 0.1)  # after the 0.05 s ramps at 2000 mm/s^2
    assert np.abs(s[cruise] / 100.0 - 1).max() < 0.01
    assert s[0] == 0 and s[-1] == pytest.approx(0, abs=1e-9)
    assert traj.duration == pytest.approx(traj.arc_length() / 100 + 100 / 2000, rel=0.01)


def test_constant_speed_slows_only_where_curvature_forces_it():
    # a hairpin-like corner: v^2 kappa <= a_max forces a slow-down there, nowhere else
    knots = np.array([[0, 0, 0], [50, 0, 0], [100, 0, 0], [105, 5, 0], [100, 10, 0], [50, 10, 0],
                      [0, 10, 0]], float)
    traj = plan(knots, v_max=400, a_max=2000, timing="constant-speed", speed=200)
    t = np.linspace(0, traj.duration, 20001)
    p, v, a = traj.sample(t)
    s = np.linalg.norm(v, axis=1)
    assert s.max() <= 200 * (1 + 1e-9)
    corner = np.linalg.norm(p - [105, 5, 0], axis=1) < 3
    assert s[corner].max() < 0.6 * 200
    straight = (p[:, 0] > 20) & (p[:, 0] < 40)
    assert np.abs(s[straight] / 200 - 1).max() < 0.01


def test_periodic_loop_is_c1_and_rests_only_at_the_seam():
    loop = rim(85)
    traj = plan(loop, beta=1.0, v_max=300, a_max=3000, timing="time-optimal", closed="periodic")
    assert len(traj.knot_times) == 86 and traj.knot_times[-1] == traj.duration
    pos, vel, _ = traj.sample(traj.knot_times)
    np.testing.assert_allclose(pos[:-1], loop, atol=1e-9)
    np.testing.assert_allclose(pos[-1], loop[0], atol=1e-9)
    assert np.linalg.norm(vel[[0, -1]], axis=1).max() < 1e-9
    assert np.linalg.norm(vel[1:-1], axis=1).min() > 50


def test_paper_closed_mode_repeats_the_first_knot():
    loop = rim(43)
    traj = plan(loop, beta=1.0, v_max=100, a_max=20000, closed="paper")
    assert len(traj.knot_times) == 44
    np.testing.assert_allclose(traj.sample(traj.duration)[0][0], loop[0], atol=1e-9)


def test_uniform_scale_refuses_a_periodic_loop():
    with pytest.raises(LimitError, match="uniform-scale.*periodic.*time-optimal"):
        plan(rim(20), v_max=100, a_max=1000, closed="periodic")


def test_sampling_at_a_controller_rate():
    traj = plan(TASK2, beta=1, v_max=1000, a_max=2000)
    t, p, v, a = traj.sample_rate(1000)
    assert t[0] == 0 and t[-1] == traj.duration
    np.testing.assert_allclose(np.diff(t)[:-1], 1e-3, rtol=1e-9)
    assert 0 < t[-1] - t[-2] <= 1e-3 + 1e-12
    assert p.shape == v.shape == a.shape == (len(t), 3)


@pytest.mark.parametrize("timing", LAWS)
def test_sampling_order_and_ends(timing):
    traj = plan(TASK2, beta=0.5, v_max=1000, a_max=2000, timing=timing)
    t = np.linspace(0, traj.duration, 1001)
    ref = traj.sample(t)
    perm = np.random.default_rng(0).permutation(len(t))
    for r, g in zip(ref, traj.sample(t[perm]), strict=True):
        np.testing.assert_array_equal(g, r[perm])
    end = traj.sample(traj.duration)
    np.testing.assert_allclose(end[0][0], TASK2[-1], atol=1e-9)
    np.testing.assert_allclose(end[1][0], 0, atol=1e-9)
    outside = traj.sample([-1.0, traj.duration + 1.0])  # clamped to the ends
    for o, e, s in zip(outside, end, traj.sample(0.0), strict=True):
        np.testing.assert_allclose(o, np.vstack([s, e]), rtol=1e-12, atol=1e-9)
    big = np.linspace(0, traj.duration, 250_001)  # many blocks of the vectorised evaluation
    np.testing.assert_allclose(traj.sample(big)[2][::250], traj.sample(big[::250])[2], rtol=0, atol=1e-12)


def test_knot_phase_counts_knots():
    traj = plan(TASK2, beta=1, v_max=1000, a_max=2000, timing="time-optimal")
    np.testing.assert_allclose(traj.knot_phase(traj.knot_times), np.arange(5), atol=1e-6)


def test_csv_export(tmp_path):
    traj = plan(TASK1, beta=0.5, v_max=1000, a_max=2000)
    out = traj.to_csv(tmp_path / "traj.csv", rate_hz=500)
    lines = out.read_text().splitlines()
    assert lines[0] == "t_s,x_mm,y_mm,z_mm,vx_mm_s,vy_mm_s,vz_mm_s,ax_mm_s2,ay_mm_s2,az_mm_s2"
    data = np.loadtxt(out, delimiter=",", skiprows=1)
    assert data[0, 0] == 0 and data[-1, 0] == pytest.approx(traj.duration, abs=1e-9)
    with pytest.raises(FileExistsError, match="exists already"):
        traj.to_csv(out)


@pytest.mark.parametrize("knots, message", [
    (np.zeros((1, 3)), "at least 2 distinct knots"),
    (np.zeros((4, 2)), r"shape \(n, 3\).*\(4, 2\)"),
    ([[0, 0, 0], [1, np.nan, 0], [2, 0, 0]], "knot 1 is not finite"),
    ([[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 0, 0]], "knots 1 and 2 coincide"),
    ("abc", "must be numbers"),
])
def test_bad_knots(knots, message):
    with pytest.raises(KnotError, match=message):
        plan(knots, v_max=100, a_max=100)


def test_duplicates_can_be_dropped_with_a_warning():
    knots = [[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 0, 0]]
    with pytest.warns(UserWarning, match="dropped 1 duplicate"):
        traj = plan(knots, v_max=100, a_max=100, drop_duplicates=True)
    assert len(traj.knots) == 3


def test_knot_error_names_the_knot():
    with pytest.raises(KnotError) as err:
        plan([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 0, 0]], v_max=1, a_max=1)
    assert err.value.index == 3


@pytest.mark.parametrize("kwargs, message", [
    (dict(v_max=0, a_max=1), "v_max must be > 0, got 0"),
    (dict(v_max=1, a_max=-5), "a_max must be > 0, got -5"),
    (dict(v_max=np.inf, a_max=1), "v_max must be a finite number, got inf"),
    (dict(v_max="100", a_max=1), "v_max must be a number, got '100'"),
    (dict(v_max=1, a_max=1, timing="constant-speed", speed=2), "speed 2.0 mm/s exceeds v_max"),
    (dict(v_max=1, a_max=1, timing="constant-speed", speed=-2), "speed must be > 0, got -2"),
    (dict(v_max=1, a_max=1, timing="time-optimal", grid=0), "grid must be an integer >= 1, got 0"),
    (dict(v_max=1, a_max=1, timing="time-optimal", grid=2.5), "grid must be an integer, got 2.5"),
])
def test_bad_limits(kwargs, message):
    with pytest.raises(LimitError, match=message) as err:
        plan(TASK1, **kwargs)
    assert err.value.name in {"v_max", "a_max", "speed", "grid"}


def test_a_bad_rate_names_itself():
    traj = plan(TASK1, v_max=1, a_max=1)
    for rate in (0.0, np.nan, "1000"):
        with pytest.raises(LimitError, match="rate_hz must be") as err:
            traj.times(rate)
        assert err.value.name == "rate_hz"


@pytest.mark.parametrize("kwargs, message", [
    (dict(beta=1.5), r"beta must be in \[0, 1\], got 1.5"),
    (dict(beta=-0.1), r"beta must be in \[0, 1\], got -0.1"),
    (dict(beta=None), "beta must be a number, got None"),
    (dict(timing="fast"), "timing must be one of 'uniform-scale', 'time-optimal', 'constant-speed'; "
                          "got 'fast'"),
    (dict(closed="yes"), "closed must be one of 'open', 'periodic', 'paper'; got 'yes'"),
    (dict(closed=1), "closed must be one of 'open', 'periodic', 'paper'; got 1"),
])
def test_bad_options(kwargs, message):
    with pytest.raises(InputError, match=message):
        plan(TASK1, v_max=1, a_max=1, **kwargs)


def test_closed_loop_needs_three_knots_and_no_repeated_seam():
    with pytest.raises(KnotError, match="at least 3 distinct knots for a closed loop"):
        plan([[0, 0, 0], [1, 0, 0]], v_max=1, a_max=1, closed="paper")
    loop = np.vstack([rim(10), rim(10)[:1]])
    with pytest.raises(KnotError, match="knots 10 and 0 coincide"):
        plan(loop, v_max=1, a_max=1, closed="periodic", timing="time-optimal")


def test_bool_closed_modes_are_aliases_of_open_and_periodic():
    loop = rim(30)
    for alias, mode in ((False, "open"), (True, "periodic")):
        a = plan(loop, v_max=300, a_max=3000, timing="time-optimal", closed=alias)
        b = plan(loop, v_max=300, a_max=3000, timing="time-optimal", closed=mode)
        assert a.closed == b.closed == mode
        np.testing.assert_array_equal(a.knot_times, b.knot_times)


# -- jerk ------------------------------------------------------------------------------------------
@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(knots=st.builds(random_knots, seed=st.integers(0, 2**31), n=st.integers(3, 40),
                       scale=st.floats(1.0, 1000.0), kind=st.sampled_from(["walk", "planar", "spiky"])),
       beta=st.sampled_from([0.0, 0.5, 1.0]), timing=st.sampled_from(LAWS))
def test_jerk_is_the_derivative_of_acceleration_and_its_steps_are_exact(knots, beta, timing):
    scale = np.ptp(knots, axis=0).max()
    traj = plan(knots, beta=beta, v_max=10.0 * scale, a_max=40.0 * scale, timing=timing,
                speed=5.0 * scale if timing == "constant-speed" else None)
    grid = traj.knot_times if not hasattr(traj.law, "t") else traj.law.t
    # inside each piece of the law: jerk = d(acc)/dt, by a central difference
    mid = 0.5 * (grid[:-1] + grid[1:])
    h = 1e-4 * np.diff(grid).min()
    fd = (traj.sample(mid + h)[2] - traj.sample(mid - h)[2]) / (2 * h)
    jerk = traj.jerk(mid)
    tol = 1e-5 * max(np.abs(jerk).max(), 1e-12) + 1e-6 * traj.max_jerk()
    assert np.abs(fd - jerk).max() <= tol + 1e-4 * np.abs(jerk).max()
    # max_jerk bounds every sample between the steps (exact for uniform-scale, sampled 48 times
    # per interval for the phase-plane laws)
    rel = 1e-9 if timing == "uniform-scale" else 1e-2
    assert np.linalg.norm(traj.jerk(dense_times(traj)), axis=1).max() <= traj.max_jerk() * (1 + rel)
    # the steps: acceleration right minus left of each break, one per interior knot
    steps = traj.acceleration_steps()
    assert steps.at_knot.sum() == len(traj.knot_times) - 2
    eps = 1e-9 * traj.duration
    jump = traj.sample(steps.t_s + eps)[2] - traj.sample(steps.t_s - eps)[2]
    assert np.abs(jump - steps.step_mm_s2).max() <= 1e-5 * (np.abs(steps.step_mm_s2).max() + 40 * scale)


def test_uniform_scale_jerk_is_constant_per_segment_and_scales_with_k_cubed():
    slow = plan(TASK2, beta=1.0, v_max=1000, a_max=2000)
    fast = plan(TASK2, beta=1.0, v_max=1000, a_max=8000)  # acceleration-bound: k halves
    ratio = slow.law.k / fast.law.k
    assert ratio == pytest.approx(2.0, rel=1e-12)
    assert fast.max_jerk() == pytest.approx(slow.max_jerk() * ratio**3, rel=1e-12)
    seg = slow.knot_times
    j = slow.jerk(np.linspace(seg[1] + 1e-6, seg[2] - 1e-6, 50))
    assert np.ptp(j, axis=0).max() == 0.0  # 6 c3 / k^3 on the segment
    # task #2 at beta = 1: the acceleration steps at every interior knot
    assert slow.acceleration_steps().magnitude_mm_s2.min() > 100.0
