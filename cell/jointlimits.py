"""Joint motion along a fixed path: the joints as a function of the path parameter, their limits
under a timing law, and the joint trajectory at the controller rate.

Pipeline (u: the path's parameter; TCP targets in the world frame, mm)::

    TCP path (positions, rotations at grid u) --solve_joint_path--> JointPath q(u), piecewise cubic
    JointPath + timing law --joint_peaks--> peak |q'|, |q''| per joint (exact per interval)
    cell.planner.plan(..., joints=JointPath) --> a timing law within the joint limits too
    JointPath + law + times --sample_joints--> JointTrajectory (t, q, q', q'' at the rate)

Along a fixed path the joints are q(u): a timing law u(t) makes them move at q'(u) u' and
accelerate at q''(u) u'^2 + q'(u) u'' (toppra's formulation), so the joint limits are
constraints of the timing law like the TCP's (:mod:`cell.timing`). IK is solved once, on the
path's phase-plane grid, and q(u) is the C2 cubic spline through those solutions; every
controller sample then takes q, q' and q'' from it (exact derivatives: no IK residual jitter
in the velocities a controller feeds forward) and is checked against its TCP target by FK.

This module imports only numpy at module level (the CLI builds options from
:class:`JointMotion`); scipy and PyBullet load when used.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .checks import check_array, check_choice, check_number

if TYPE_CHECKING:
    from collections.abc import Callable

    from .arm import Arm
    from .ik import JointTrajectory
    from .timing import PhasePlane, UniformScale

__all__ = ["JointMotion", "JOINT_LIMIT_ACTIONS", "FALLBACK_ACCELERATION_RAD_S2", "JointPath",
           "JointPeaks", "acceleration_limits", "sampled_path", "solve_joint_path", "joint_peaks",
           "sample_joints", "check_joint_limits"]

logger = logging.getLogger(__name__)

JOINT_LIMIT_ACTIONS = ("retime", "stop")
"""What the cell does with a plan that breaks a joint limit: re-time it within every limit (and
say so), or stop naming the joint and the sample."""

FALLBACK_ACCELERATION_RAD_S2 = 10.0
"""Joint acceleration limit [rad/s^2] for an arm whose profile gives none (URDFs carry no
acceleration limits). Conservative on purpose: industrial 6-axis arms of this class allow about
10-40 rad/s^2 on the main axes and more on the wrist, so 10 on every joint keeps any of them
within its limits at the price of some cycle time; set
``RobotProfile.joint_acceleration_limit_rad_s2`` for the real values."""

MAX_RETIME = 20.0
"""A re-timing that would stretch the cycle more than this means the joints jump (a
singularity or a change of IK branch), not a fast path: refused."""

RESIDUAL_MM, RESIDUAL_DEG = 0.01, 0.01
"""How far FK at a controller sample may be from its TCP target: beyond it the joint path does
not follow the TCP path between its IK points (the joints jump there)."""


@dataclass(frozen=True)
class JointMotion:
    """How the cell turns the TCP path into joint motion (``RunSettings.joints``).

    Attributes:
        on_limit: one of :data:`JOINT_LIMIT_ACTIONS`: ``retime`` (a plan that would break a
            joint limit is re-timed within every limit, and the run says by how much) or
            ``stop`` (the run fails naming the joint and the sample).
        normal_smoothing_mm: sigma in [mm] of the Gaussian along the loop that the knots'
            normals and tangents are averaged with before the nozzle frames are splined
            (0: none; see :func:`cell.toolframes.smooth_along`).
        max_tilt_deg: the most the nozzle leans from vertical in [deg]; steeper (smoothed)
            normals are leaned back to it (:func:`cell.toolframes.cap_tilt`). The default sole's
            knots lean up to 12 deg; random soles' toes up to 45 deg, where the Indy7's wrist
            followed them into the belt or the sole.
    """

    on_limit: str = "retime"
    normal_smoothing_mm: float = 8.0
    max_tilt_deg: float = 20.0

    def __post_init__(self):
        check_choice(self.on_limit, "joints.on_limit", JOINT_LIMIT_ACTIONS)
        check_number(self.normal_smoothing_mm, "joints.normal_smoothing_mm", low=0.0, high=100.0)
        check_number(self.max_tilt_deg, "joints.max_tilt_deg", low=0.0, high=90.0)


@dataclass(frozen=True, eq=False)
class JointPath:
    """The joints along a fixed path as a piecewise cubic of the path parameter u, with limits.

    Attributes:
        params: (M+1,) breakpoints in u (for a cell's path, its phase-plane grid).
        coeffs: (M, 4, dof) q(u) = c0 + c1 tau + c2 tau^2 + c3 tau^3 on each interval,
            tau = u - params[i]; rad, rad/u, ...
        joint_names: (dof,) URDF names, base to tool.
        velocity_limit: (dof,) joint velocity limits in [rad/s].
        acceleration_limit: (dof,) joint acceleration limits in [rad/s^2].
    """

    params: np.ndarray
    coeffs: np.ndarray
    joint_names: tuple[str, ...]
    velocity_limit: np.ndarray
    acceleration_limit: np.ndarray

    @classmethod
    def through(cls, u, q_rad, joint_names, velocity_limit, acceleration_limit) -> JointPath:
        """The C2 cubic spline (not-a-knot ends) through joint values ``q_rad`` (M+1, dof) at
        increasing parameters ``u`` (M+1,)."""
        from scipy.interpolate import CubicSpline

        u = check_array(u, "u", (None,), min_rows=2)
        q = check_array(q_rad, "q_rad", (len(u), None))
        names = tuple(joint_names)
        dof = q.shape[1]
        vel = check_array(velocity_limit, "velocity_limit", (dof,))
        acc = check_array(acceleration_limit, "acceleration_limit", (dof,))
        if len(names) != dof or vel.min() <= 0 or acc.min() <= 0:
            raise _input_error(f"need {dof} joint names and positive limits, got {names}, "
                               f"{vel.tolist()}, {acc.tolist()}")
        c = CubicSpline(u, q, axis=0).c  # (4, M, dof), highest power first
        return cls(u, np.ascontiguousarray(c[::-1].transpose(1, 0, 2)), names, vel, acc)

    @property
    def dof(self) -> int:
        """Number of joints."""
        return self.coeffs.shape[2]

    def evaluate(self, u) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, q', q'') at parameters ``u`` (N,), each (N, dof): rad, rad/u, rad/u^2."""
        u = np.atleast_1d(np.asarray(u, dtype=float))
        i = np.clip(np.searchsorted(self.params, u, side="right") - 1, 0, len(self.coeffs) - 1)
        t = (u - self.params[i])[:, None]
        c0, c1, c2, c3 = (self.coeffs[i, k] for k in range(4))
        return (c0 + t * (c1 + t * (c2 + t * c3)), c1 + t * (2.0 * c2 + 3.0 * t * c3),
                2.0 * c2 + 6.0 * t * c3)

    def refine(self, breaks) -> JointPath:
        """The same q(u) over finer ``breaks`` (sorted, holding every ``params`` value)."""
        breaks = np.asarray(breaks, dtype=float)
        if len(breaks) == len(self.params) and np.array_equal(breaks, self.params):
            return self
        i = np.clip(np.searchsorted(self.params, breaks[:-1], side="right") - 1, 0,
                    len(self.coeffs) - 1)
        t0 = (breaks[:-1] - self.params[i])[:, None]
        c0, c1, c2, c3 = (self.coeffs[i, k] for k in range(4))
        coeffs = np.stack([c0 + t0 * (c1 + t0 * (c2 + t0 * c3)), c1 + t0 * (2.0 * c2 + 3.0 * t0 * c3),
                           c2 + 3.0 * t0 * c3, c3], axis=1)
        return JointPath(breaks, coeffs, self.joint_names, self.velocity_limit,
                         self.acceleration_limit)


@dataclass(frozen=True)
class JointPeaks:
    """The largest joint velocities and accelerations of a timing law along a joint path.

    Exact per grid interval for the acceleration (a quadratic there); the velocity is bounded
    by max |q'| times the interval's largest u' (what the phase-plane law holds).

    Attributes:
        velocity_rad_s: (dof,) peak |joint velocity|; ``t_velocity_s`` (dof,) where [s].
        acceleration_rad_s2: (dof,) peak |joint acceleration|; ``t_acceleration_s`` (dof,).
        velocity_ratio, acceleration_ratio: (dof,) the peaks over the limits (<= 1: held).
    """

    velocity_rad_s: np.ndarray
    t_velocity_s: np.ndarray
    acceleration_rad_s2: np.ndarray
    t_acceleration_s: np.ndarray
    velocity_ratio: np.ndarray
    acceleration_ratio: np.ndarray

    @property
    def ratio(self) -> float:
        """The largest of all ratios (<= 1: every limit held)."""
        return float(max(self.velocity_ratio.max(), self.acceleration_ratio.max()))

    @property
    def worst(self) -> tuple[int, str]:
        """(joint index, "velocity" or "acceleration") of the largest ratio."""
        jv, ja = int(np.argmax(self.velocity_ratio)), int(np.argmax(self.acceleration_ratio))
        if self.velocity_ratio[jv] >= self.acceleration_ratio[ja]:
            return jv, "velocity"
        return ja, "acceleration"


def acceleration_limits(profile_limits, dof: int) -> np.ndarray:
    """(dof,) joint acceleration limits [rad/s^2]: the profile's, or
    :data:`FALLBACK_ACCELERATION_RAD_S2` on every joint when it gives none."""
    if profile_limits is None:
        return np.full(dof, FALLBACK_ACCELERATION_RAD_S2)
    acc = np.asarray(profile_limits, dtype=float).reshape(-1)
    if acc.shape != (dof,):
        raise _input_error(f"robot.joint_acceleration_limit_rad_s2 has {acc.size} values; the "
                           f"arm has {dof} joints")
    return acc


def sampled_path(t_s, positions_mm, velocities_mm_s=None):
    """A TCP trajectory given as samples, as a path whose parameter is the samples' time:
    the cubic Hermite through positions and velocities (N, 3) at times (N,), or, without
    velocities, the C2 cubic spline through the positions. Returned in the
    :class:`cell.spline.CatmullRom` container the timing laws take (``params`` = ``t_s``), so a
    law on it with ``max_rate=1`` is never faster than the samples' own timing."""
    from scipy.interpolate import CubicHermiteSpline, CubicSpline

    from .spline import CatmullRom

    t = check_array(t_s, "t_s", (None,), min_rows=2)
    if not np.all(np.diff(t) > 0):
        raise _input_error(f"t_s must increase; sample {int(np.argmin(np.diff(t))) + 1} does not")
    p = check_array(positions_mm, "positions_mm", (len(t), 3))
    if velocities_mm_s is None:
        pp = CubicSpline(t, p, axis=0)
    else:
        pp = CubicHermiteSpline(t, p, check_array(velocities_mm_s, "velocities_mm_s",
                                                  (len(t), 3)), axis=0)
    return CatmullRom(p, t - t[0], np.ascontiguousarray(pp.c[::-1].transpose(1, 0, 2)), False, 1.0)


COARSE_STEP = 12
"""Grid points per IK solve in order along the path (:func:`solve_joint_path`); the others are
solved at once from the joint spline through those (:func:`cell.ik.solve_near`). At 12 (about
5 mm apart on the default rim; the start search follows the path 17 mm apart) the IK of a
2 000-point grid takes 11 ms instead of 42 ms one point after another, and the joints differ
by 5e-7 rad, inside the IK's tolerance (``benchmarks/bench_robot.py``, "grid IK")."""


def solve_joint_path(arm: Arm, u, tcp: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
                     *, acceleration_limit=None, q0=None, progress: bool = False,
                     rounds: int = 4) -> JointPath:
    """IK at every grid parameter of a TCP path, the joint path through the solutions, and more
    IK points wherever that joint path leaves the TCP path between them.

    After the first solve, FK at every interval's midpoint is compared with the TCP path there;
    where they are more than a quarter of :data:`RESIDUAL_MM` / :data:`RESIDUAL_DEG` apart
    (a sharp turn of the path between grid points) the midpoint is solved too (from the joint
    path's value there) and added, at most ``rounds`` times.

    Args:
        arm: the arm.
        u: (M+1,) increasing path parameters (e.g. :func:`cell.timing.grid_breaks`).
        tcp: ``tcp(u) -> ((N, 3) TCP targets mm, (N, 3, 3) rotations)``, world frame.
        acceleration_limit: (dof,) joint acceleration limits [rad/s^2] (default: the fallback).
        q0: (dof,) seed of the first IK solve (default ``arm.home_rad``).
        progress: a tqdm bar.
        rounds: how many times midpoints may be added.

    Raises:
        ReachError: a target out of reach, at a joint limit, or not met (``index``: the grid
            point).
    """
    from .ik import solve_near, solve_points, tcp_residuals

    u = check_array(u, "u", (None,), min_rows=2)
    if not np.all(np.diff(u) > 0):
        raise _input_error("u must increase")
    acc = acceleration_limits(acceleration_limit, arm.dof)
    # tight tolerances: the residual's jitter from point to point would be curvature of q(u).
    # The branch is followed in order at every COARSE_STEP-th point (warm-started, as solve_ik
    # does); every point is then solved at once from the joint spline through those.
    p, r = tcp(u)
    coarse = np.unique(np.r_[np.arange(0, len(u), COARSE_STEP), len(u) - 1])
    q_c, _, _ = solve_points(arm, p[coarse], r[coarse], t_s=1e-3 * coarse, q0=q0, tol_mm=1e-4,
                             tol_deg=1e-4, progress=progress)
    seeds = JointPath.through(u[coarse], q_c, arm.joint_names, arm.velocity_limit, acc)
    q = solve_near(arm, p, r, seeds.evaluate(u)[0])
    path = JointPath.through(u, q, arm.joint_names, arm.velocity_limit, acc)
    for _ in range(rounds):
        mid = 0.5 * (u[:-1] + u[1:])
        p_mid, r_mid = tcp(mid)
        pres, ores = tcp_residuals(arm, path.evaluate(mid)[0], p_mid, r_mid)
        bad = np.flatnonzero((pres > RESIDUAL_MM / 4) | (ores > RESIDUAL_DEG / 4))
        if not bad.size:
            break
        logger.info("joint path: %d more IK points where it leaves the TCP path", bad.size)
        q_mid = solve_near(arm, p_mid[bad], r_mid[bad], path.evaluate(mid[bad])[0])
        order = np.argsort(np.concatenate([u, mid[bad]]), kind="stable")
        u, q = np.concatenate([u, mid[bad]])[order], np.vstack([q, q_mid])[order]
        path = JointPath.through(u, q, arm.joint_names, arm.velocity_limit, acc)
    return path


def _law_grid(path: JointPath, law: UniformScale | PhasePlane):
    """The grid both the path and the law are polynomial on, and the law's u'^2 at its points
    and u'' per interval: (JointPath on that grid, x (K+1,), w (K,))."""
    from .timing import PhasePlane

    if not isinstance(law, PhasePlane):
        x = np.full(len(path.params), 1.0 / law.k**2)
        return path, x, np.zeros(len(path.params) - 1)
    grid = np.union1d(law.u, path.params)
    grid = grid[(grid >= path.params[0]) & (grid <= path.params[-1])]
    x = np.interp(grid, law.u, law.ud**2)  # x = u'^2 is linear in u on each of the law's intervals
    j = np.clip(np.searchsorted(law.u, grid[:-1], side="right") - 1, 0, len(law.udd) - 1)
    return path.refine(grid), x, law.udd[j]


def joint_peaks(path: JointPath, law: UniformScale | PhasePlane) -> JointPeaks:
    """Peak joint velocity and acceleration of ``law`` along ``path`` (same parameter u)."""
    from .timing import acceleration_peaks, slope_peaks

    fine, x, w = _law_grid(path, law)
    h = np.diff(fine.params)
    vel = slope_peaks(fine.coeffs, h[:, None]) * np.sqrt(np.maximum(x[:-1], x[1:]))[:, None]
    acc = acceleration_peaks(fine.coeffs, h, x[:-1], w)
    iv, ia = np.argmax(vel, axis=0), np.argmax(acc, axis=0)
    cols = np.arange(path.dof)
    t = law.time_at(fine.params[:-1])
    pv, pa = vel[iv, cols], acc[ia, cols]
    return JointPeaks(pv, t[iv], pa, t[ia], pv / path.velocity_limit,
                      pa / path.acceleration_limit)


def check_joint_limits(path: JointPath, law: UniformScale | PhasePlane, rate_hz: float,
                       *, tol: float = 1e-6) -> JointPeaks:
    """The law's joint peaks, or :class:`~cell.errors.JointLimitError` for the worst joint if
    any limit is broken by more than ``tol`` (relative), naming the joint and the sample."""
    from .errors import JointLimitError

    peaks = joint_peaks(path, law)
    if peaks.ratio <= 1.0 + tol:
        return peaks
    j, kind = peaks.worst
    if kind == "velocity":
        value, limit, t, unit = (peaks.velocity_rad_s[j], path.velocity_limit[j],
                                 peaks.t_velocity_s[j], "rad/s")
    else:
        value, limit, t, unit = (peaks.acceleration_rad_s2[j], path.acceleration_limit[j],
                                 peaks.t_acceleration_s[j], "rad/s^2")
    sample = int(round(float(t) * rate_hz))
    name = path.joint_names[j]
    raise JointLimitError(f"joint '{name}' would reach {value:.3g} {unit} in {kind} at sample "
                          f"{sample} (t = {float(t):.3f} s), {100 * value / limit:.0f} % of its "
                          f"limit {limit:.3g} {unit}", name, sample, kind, float(value),
                          float(limit))


def sample_joints(arm: Arm, path: JointPath, law: UniformScale | PhasePlane, t_s,
                  tcp: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]], *,
                  slowdown: float = 1.0) -> JointTrajectory:
    """The joint trajectory at controller times: q, q' and q'' from the joint path under the
    law, every sample checked by FK against its TCP target.

    Args:
        arm: the arm (its world is used for FK).
        path: the joints along the path.
        law: the timing law (u, u', u'' at ``t_s``).
        t_s: (N,) sample times in [s], within [0, law.duration].
        tcp: ``tcp(u) -> ((N, 3) targets mm, (N, 3, 3) rotations)``, world frame.
        slowdown: the law's duration over the planned one (> 1: re-timed), recorded.

    Raises:
        ReachError: a sample beyond a joint's position limits, or whose FK misses its target by
            more than :data:`RESIDUAL_MM` / :data:`RESIDUAL_DEG` (the joints jump between IK
            points); ``index`` the sample.
    """
    from .errors import ReachError
    from .ik import JointTrajectory, tcp_residuals

    t = check_array(t_s, "t_s", (None,), min_rows=1)
    u, ud, udd = law.param(np.clip(t, 0.0, law.duration))
    u = np.broadcast_to(u, t.shape)
    q, q1, q2 = path.evaluate(u)
    ud, udd = np.broadcast_to(ud, t.shape)[:, None], np.broadcast_to(udd, t.shape)[:, None]
    out = (q < arm.lower_rad - 1e-9) | (q > arm.upper_rad + 1e-9)
    if out.any():  # the spline between IK points (each within the limits) may not overshoot
        k, j = (int(i) for i in np.argwhere(out)[0])
        raise ReachError(f"sample {k} (t = {t[k]:.3f} s): joint '{arm.joint_names[j]}' at "
                         f"{q[k, j]:.4f} rad is beyond its limits [{arm.lower_rad[j]:.4f}, "
                         f"{arm.upper_rad[j]:.4f}] rad", index=k, reason="joint limit")
    targets, rot = tcp(u)
    pres, ores = tcp_residuals(arm, q, targets, rot)
    bad = np.flatnonzero((pres > RESIDUAL_MM) | (ores > RESIDUAL_DEG))
    if bad.size:
        k = int(bad[0])
        raise ReachError(f"sample {k} (t = {t[k]:.3f} s): the joints miss the TCP target by "
                         f"{pres[k]:.3g} mm / {ores[k]:.3g} deg between IK points: the path "
                         "passes a singularity or the IK changed branch", index=k,
                         reason="joint jump")
    return JointTrajectory(t, q, arm.joint_names, targets, rot, pres, ores, arm.velocity_limit,
                           slowdown=float(slowdown), slowed=slowdown > 1.0 + 1e-9,
                           qd_rad_s=q1 * ud, qdd_rad_s2=q2 * ud**2 + q1 * udd,
                           acceleration_limit=path.acceleration_limit)


def _input_error(message: str):
    from .errors import InputError

    return InputError(message)
