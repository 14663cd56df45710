"""Joint limits inside the timing laws: a joint path q(u), its exact peaks, laws that hold them
everywhere (not only at grid points), re-timing a sampled trajectory, and toppra's optimum."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import cell
from cell.errors import InputError, JointLimitError
from cell.jointlimits import JointPath, check_joint_limits, joint_peaks, sampled_path
from cell.timing import Limits, UniformScale, grid_breaks, phase_plane

RIM = np.column_stack([145.0 * np.cos(th := np.linspace(0, 2 * np.pi, 43, endpoint=False)),
                       52.5 * np.sin(th) * (1 - 0.15 * np.cos(th)), 5.0 * np.sin(2 * th)])
V_J = np.array([2.6, 2.6, 3.1, 3.1, 3.1, 3.1])  # rad/s


def fake_arm(points, seed=0):
    """Six 'joints' that are smooth nonlinear functions of the TCP position (rad): a stand-in
    for IK that needs no PyBullet."""
    rng = np.random.default_rng(seed)
    lin, freq = rng.normal(0, 0.004, (3, 6)), rng.normal(0, 0.02, (3, 6))
    return points @ lin + np.sin(points @ freq)


def joint_path(traj, acc=4.0, seed=0, grid=cell.planner.DEFAULT_GRID):
    u = grid_breaks(traj.spline, grid)
    return JointPath.through(u, fake_arm(traj.spline(u), seed), [f"j{k}" for k in range(6)], V_J,
                             np.full(6, acc))


def dense(law, per_interval=24, path=None):
    """Times filling every interval of a law's grid (and of the joint path's)."""
    grid = law.t if hasattr(law, "t") else np.linspace(0, law.duration, 2001)
    if path is not None:
        grid = np.union1d(grid, law.time_at(path.params))
    f = np.linspace(0.0, 1.0, per_interval + 1)
    return np.unique((grid[:-1, None] + np.diff(grid)[:, None] * f).ravel())


def joint_motion(path, law, t):
    u, ud, udd = law.param(t)
    q, q1, q2 = path.evaluate(np.broadcast_to(u, t.shape))
    ud, udd = np.broadcast_to(ud, t.shape)[:, None], np.broadcast_to(udd, t.shape)[:, None]
    return q1 * ud, q2 * ud**2 + q1 * udd


def ratios(path, law):
    qd, qdd = joint_motion(path, law, dense(law, path=path))
    return (np.abs(qd) / path.velocity_limit).max(), (np.abs(qdd) / path.acceleration_limit).max()


@pytest.fixture(scope="module")
def fast_rim():
    """A time-optimal rim that is too fast for the fake arm's joints."""
    return cell.plan(RIM, beta=1.0, v_max=500, a_max=2000, timing="time-optimal", closed="periodic")


def test_joint_path_through_samples_evaluates_and_refines():
    u = np.linspace(0.0, 10.0, 41)
    q = np.column_stack([np.sin(u), u**2 / 10, np.cos(2 * u)])
    path = JointPath.through(u, q, ["a", "b", "c"], [1.0, 1, 1], [2.0, 2, 2])
    x = np.linspace(0.0, 10.0, 1001)
    p, p1, p2 = path.evaluate(x)
    np.testing.assert_allclose(path.evaluate(u)[0], q, atol=1e-12)
    np.testing.assert_allclose(p[:, 1], x**2 / 10, atol=1e-9)  # a quadratic, exactly
    np.testing.assert_allclose(p1[1:-1], np.gradient(p, x, axis=0)[1:-1], atol=2e-3)
    np.testing.assert_allclose(p2[:, 1], 0.2, atol=1e-9)
    fine = path.refine(np.sort(np.concatenate([u, u[:-1] + 0.1])))
    for got, want in zip(fine.evaluate(x), (p, p1, p2), strict=True):
        np.testing.assert_allclose(got, want, atol=1e-12)
    with pytest.raises(InputError, match="need 3 joint names and positive limits"):
        JointPath.through(u, q, ["a", "b"], [1.0, 1, 1], [2.0, 2, 2])


def test_phase_plane_holds_joint_limits_between_grid_points(fast_rim):
    path = joint_path(fast_rim)
    free_v, free_a = ratios(path, fast_rim.law)
    assert free_a > 3.0  # the task-space plan breaks the joints' acceleration limits
    law = phase_plane(fast_rim.spline, fast_rim.limits, joints=path)
    v, a = ratios(path, law)
    assert v <= 1.0 + 1e-9 and a <= 1.0 + 1e-9
    assert a > 0.97  # and uses them: time-optimal, not merely safe
    assert law.duration > fast_rim.duration
    # the TCP limits still hold
    traj = cell.planner.Trajectory(fast_rim.knots, fast_rim.spline, law, "time-optimal",
                                   fast_rim.limits, "periodic")
    assert traj.max_speed() <= 500 * (1 + 1e-9) and traj.max_acceleration() <= 2000 * (1 + 1e-6)


def test_peaks_are_exact_and_name_the_joint_and_sample(fast_rim):
    path = joint_path(fast_rim)
    for law in (fast_rim.law, UniformScale(0.02, fast_rim.spline.length_param)):
        peaks = joint_peaks(path, law)
        qd, qdd = joint_motion(path, law, dense(law, 48, path))
        sampled = np.abs(qdd).max(axis=0)  # exact: at least the samples' peak, and close to it
        assert np.all(peaks.acceleration_rad_s2 >= sampled * (1 - 1e-12))
        np.testing.assert_allclose(peaks.acceleration_rad_s2, sampled, rtol=1e-3)
        # the velocity peak is the bound the law holds: max |q'| times the interval's max u'
        assert np.all(peaks.velocity_rad_s >= np.abs(qd).max(axis=0) * (1 - 1e-9))
        np.testing.assert_allclose(peaks.velocity_rad_s, np.abs(qd).max(axis=0), rtol=5e-3)
    with pytest.raises(JointLimitError) as err:
        check_joint_limits(path, fast_rim.law, 1000.0)
    e = err.value
    j = path.joint_names.index(e.joint)
    peaks = joint_peaks(path, fast_rim.law)
    assert e.kind == "acceleration" and e.value == pytest.approx(peaks.acceleration_rad_s2[j])
    t = dense(fast_rim.law, 48)
    _, qdd = joint_motion(path, fast_rim.law, t)
    assert abs(e.sample - t[np.argmax(np.abs(qdd[:, j]))] * 1000) <= 2
    assert f"joint '{e.joint}'" in str(e) and f"sample {e.sample}" in str(e)
    assert e.limit == 4.0 and e.name == e.joint


@pytest.mark.parametrize("timing", ["uniform-scale", "time-optimal", "constant-speed"])
def test_plan_with_joints_holds_every_limit(timing):
    closed = "paper" if timing == "uniform-scale" else "periodic"
    kw = dict(beta=1.0, v_max=300, a_max=2000, timing=timing, closed=closed, speed=250.0
              if timing == "constant-speed" else None)
    free = cell.plan(RIM, **kw)
    path = joint_path(free, acc=3.0, seed=3)
    held = cell.plan(RIM, **kw, joints=path)
    v, a = ratios(path, held.law)
    assert max(v, a) <= 1.0 + 1e-9
    assert max(v, a) > 0.99  # tight: the binding joint reaches its limit
    assert held.duration > free.duration
    assert held.max_speed() <= 300 * (1 + 1e-9) and held.max_acceleration() <= 2000 * (1 + 1e-6)


def test_sampled_trajectory_is_retimed_never_faster(fast_rim):
    t = fast_rim.times(1000.0)
    pos, vel, _ = fast_rim.sample(t)
    path = sampled_path(t, pos, vel)
    np.testing.assert_allclose(path(t), pos, atol=1e-9)
    joints = JointPath.through(path.params, fake_arm(pos), [f"j{k}" for k in range(6)], V_J,
                               np.full(6, 4.0))
    law = phase_plane(path, Limits(500.0, 2000.0), joints=joints, max_rate=1.0)
    assert law.ud.max() <= 1.0 + 1e-12  # never faster than the samples' own timing
    v, a = ratios(joints, law)
    assert max(v, a) <= 1.0 + 1e-9
    with pytest.raises(InputError, match="t_s must increase; sample 3"):
        sampled_path(np.r_[0.0, 1, 2, 2, 3], np.zeros((5, 3)))


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 1000), acc=st.floats(0.5, 50.0), v_max=st.floats(50.0, 800.0),
       per_axis=st.booleans())
def test_any_joint_path_keeps_its_limits(seed, acc, v_max, per_axis):
    free = cell.plan(RIM, beta=0.5, v_max=v_max, a_max=3000, timing="time-optimal",
                     closed="periodic", per_axis=per_axis, grid=600)
    path = joint_path(free, acc=acc, seed=seed, grid=600)
    held = cell.plan(RIM, beta=0.5, v_max=v_max, a_max=3000, timing="time-optimal",
                     closed="periodic", per_axis=per_axis, grid=600, joints=path)
    v, a = ratios(path, held.law)
    assert max(v, a) <= 1.0 + 1e-9
    assert held.duration >= free.duration * (1 - 1e-9)


def test_joints_must_share_the_paths_grid(fast_rim):
    path = joint_path(fast_rim)
    off = JointPath(path.params[1:], path.coeffs[1:], path.joint_names, V_J, np.full(6, 4.0))
    with pytest.raises(InputError, match="must span the path's parameter range"):
        phase_plane(fast_rim.spline, fast_rim.limits, joints=off)


def test_duration_is_toppras_optimum_within_one_percent(fast_rim):
    toppra = pytest.importorskip("toppra")
    import logging

    import toppra.algorithm as algo
    import toppra.constraint as constraint

    logging.getLogger("toppra").setLevel(logging.ERROR)
    sp = fast_rim.spline
    limits = Limits(500.0, 2000.0, per_axis=True)
    free = cell.plan(RIM, beta=1.0, v_max=500, a_max=2000, timing="time-optimal",
                     closed="periodic", per_axis=True)
    path = joint_path(free)
    ours = phase_plane(sp, limits, joints=path)
    end = sp.params[-1]

    class Path(toppra.interpolator.AbstractGeometricPath):  # joints and TCP, s in [0, 1]
        dof, path_interval, waypoints = 9, np.array([0.0, 1.0]), None

        def __call__(self, s, order=0):
            u = np.atleast_1d(s) * end
            return np.hstack([path.evaluate(u)[order], sp.evaluate(u, order=order)[order]]) \
                * end**order

    box = np.concatenate([V_J, [500.0] * 3]), np.concatenate([[4.0] * 6, [2000.0] * 3])
    inst = algo.TOPPRA([constraint.JointVelocityConstraint(np.column_stack([-box[0], box[0]])),
                        constraint.JointAccelerationConstraint(np.column_stack([-box[1], box[1]]))],
                       Path(), gridpoints=np.linspace(0, 1, 8001),
                       parametrizer="ParametrizeConstAccel")
    best = inst.compute_trajectory().duration
    # toppra holds the limits at its grid points only, so it may be a hair faster than optimal
    assert best * 0.998 <= ours.duration <= best * 1.01
