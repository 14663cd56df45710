"""The task-space trajectory planner: ``plan()`` and the ``Trajectory`` it returns.

``plan`` puts the paper's Catmull-Rom path (:mod:`cell.spline`) through the knots and times it
with one of the laws of :mod:`cell.timing`. All positions are in mm, in the frame the knots are
given in; times in s.
"""

from __future__ import annotations

import logging
import os
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .checks import check_choice, check_int, check_number
from .errors import CellWarning, KnotError, LimitError
from .io import write_csv
from .limits import MAX_COORD_MM, MAX_DURATION_S, check_plan_size, check_samples, rest_to_rest_s
from .spline import CatmullRom, eval_jerk, eval_timed
from .timing import Limits, PhasePlane, UniformScale, phase_plane, uniform_scale_factor

if TYPE_CHECKING:
    from .jointlimits import JointPath

__all__ = ["TIMING_LAWS", "CLOSED_MODES", "TRAJECTORY_COLUMNS", "DEFAULT_GRID", "Trajectory",
           "AccelerationSteps", "plan", "check_knots", "sample_times", "plot_trajectory"]

logger = logging.getLogger(__name__)

TIMING_LAWS = ("uniform-scale", "time-optimal", "constant-speed")

TRAJECTORY_COLUMNS = ("t_s", "x_mm", "y_mm", "z_mm", "vx_mm_s", "vy_mm_s", "vz_mm_s",
                      "ax_mm_s2", "ay_mm_s2", "az_mm_s2")

DEFAULT_GRID = 2000
"""About how many phase-plane intervals the time-optimal laws use by default."""

CLOSED_MODES = ("open", "periodic", "paper")
"""How ``plan`` treats the knots: an open path, a C1 periodic loop, or the paper's loop."""

_CLOSED_ALIASES = {False: "open", True: "periodic"}  # the bool spelling older callers use


@dataclass(frozen=True, eq=False)
class AccelerationSteps:
    """Where a trajectory's acceleration is discontinuous: its jerk is a Dirac there.

    The Catmull-Rom path is C1, so its acceleration steps at every interior knot; a phase-plane
    law's u'' is piecewise constant, so the tangential acceleration also steps at its grid
    points. (Starting and stopping are steps from and to rest: not listed.)

    Attributes:
        t_s: (m,) when, in [s].
        step_mm_s2: (m, 3) acceleration right minus left of the step in [mm/s^2].
        at_knot: (m,) bool, the step is at a knot (else at a grid point of the law).
    """

    t_s: np.ndarray
    step_mm_s2: np.ndarray
    at_knot: np.ndarray

    @property
    def magnitude_mm_s2(self) -> np.ndarray:
        """(m,) |step| in [mm/s^2]."""
        return np.linalg.norm(self.step_mm_s2, axis=1)

    def max_at_knots(self) -> float:
        """The largest step at a knot in [mm/s^2] (0 without interior knots)."""
        m = self.magnitude_mm_s2[self.at_knot]
        return float(m.max()) if len(m) else 0.0


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A timed TCP trajectory through knots.

    Attributes:
        knots: (n, 3) the knots as given, mm.
        spline: the geometric path (for ``closed="paper"`` it runs through the knots and back to
            the first one).
        law: the timing law (``UniformScale`` or ``PhasePlane``).
        timing: the law's name.
        limits: the limits it was planned for.
        closed: "open", "periodic" or "paper".
        knot_times: times [s] at which the path passes each knot; for closed paths one more
            entry, the return to the first knot (= ``duration``).
    """

    knots: np.ndarray
    spline: CatmullRom
    law: UniformScale | PhasePlane
    timing: str
    limits: Limits
    closed: str
    knot_times: np.ndarray = field(init=False)

    def __post_init__(self):
        t = self.law.time_at(self.spline.params)
        t[0], t[-1] = 0.0, self.law.duration
        object.__setattr__(self, "knot_times", t)

    @property
    def duration(self) -> float:
        """Motion time in [s]."""
        return float(self.law.duration)

    @property
    def beta(self) -> float:
        """The knot-time exponent of the path."""
        return self.spline.beta

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Position [mm], velocity [mm/s] and acceleration [mm/s^2] at times ``t`` [s].

        Args:
            t: (N,) times in [0, duration] (values outside are clamped to the ends).

        Returns:
            ``(pos, vel, acc)``, each of shape (N, 3).
        """
        t = np.atleast_1d(np.asarray(t, dtype=float))
        if isinstance(self.law, PhasePlane):  # UniformScale clamps u itself, in place
            t = np.clip(t, 0.0, self.duration)
        u, ud, udd = self.law.param(t)
        return eval_timed(self.spline.params, self.spline.coeffs, u, ud, udd)

    def jerk(self, t) -> np.ndarray:
        """Jerk [mm/s^3] at times ``t`` [s], analytic: (N, 3).

        Between the acceleration's steps (:meth:`acceleration_steps`: at the knots, and at the
        grid points of a phase-plane law) the jerk is finite and this is it; at a step it is a
        Dirac of the step's weight, left out here (the right limit is returned). Under
        uniform scaling it is constant on each segment, ``6 c3 / k^3``.
        """
        t = np.clip(np.atleast_1d(np.asarray(t, dtype=float)), 0.0, self.duration)
        u, ud, udd = self.law.param(t)
        return eval_jerk(self.spline.params, self.spline.coeffs, u, ud, udd)

    def max_jerk(self) -> float:
        """Maximum jerk [mm/s^3] between the acceleration's steps (norm, or largest axis with
        per-axis limits): exact for uniform-scale, sampled 48 times per grid interval for the
        phase-plane laws (16 gave 1.3 % under a 24-sample check on a spiky path). The steps
        themselves: :meth:`acceleration_steps`."""
        if isinstance(self.law, UniformScale):
            c3 = 6.0 * self.spline.coeffs[:, 3]
            j = np.abs(c3).max() if self.limits.per_axis else np.linalg.norm(c3, axis=1).max()
            return float(j / self.law.k**3)
        return float(_dense_max(self, 3, per_interval=48))

    def acceleration_steps(self) -> AccelerationSteps:
        """The acceleration's discontinuities, exactly: at each interior knot the path's second
        derivative steps (times u'^2), at a phase-plane grid point u'' does (times P')."""
        sp = self.spline
        knot_u = sp.params[1:-1]
        if isinstance(self.law, PhasePlane):
            law = self.law
            u, t, ud = law.u[1:-1], law.t[1:-1], law.ud[1:-1]
            w_left, w_right = law.udd[:-1], law.udd[1:]
            at_knot = np.isin(u, knot_u)
        else:
            u = knot_u
            t, ud = self.law.time_at(u), np.full(len(u), 1.0 / self.law.k)
            w_left = w_right = np.zeros(len(u))
            at_knot = np.ones(len(u), dtype=bool)
        right = np.clip(np.searchsorted(sp.params, u, side="right") - 1, 0, sp.n_segments - 1)
        left = np.where(at_knot, right - 1, right)

        def second(seg):
            return 2.0 * sp.coeffs[seg, 2] + 6.0 * (u - sp.params[seg])[:, None] * sp.coeffs[seg, 3]

        tau = (u - sp.params[right])[:, None]
        first = sp.coeffs[right, 1] + tau * (2.0 * sp.coeffs[right, 2] + 3.0 * tau * sp.coeffs[right, 3])
        step = (second(right) - second(left)) * (ud**2)[:, None] + first * (w_right - w_left)[:, None]
        return AccelerationSteps(np.asarray(t, dtype=float), step, at_knot)

    def times(self, rate_hz: float) -> np.ndarray:
        """Sample times at ``rate_hz``: 0, 1/rate, ..., and exactly ``duration`` last.

        Raises:
            LimitError: more than :data:`cell.limits.MAX_SAMPLES` samples (``name="rate_hz"``).
        """
        return sample_times(self.duration, rate_hz)

    def sample_rate(self, rate_hz: float):
        """``(t, pos, vel, acc)`` at a controller rate (see :meth:`times`)."""
        t = self.times(rate_hz)
        return (t, *self.sample(t))

    def knot_phase(self, t) -> np.ndarray:
        """Fractional knot index at times ``t``: i at knot i, i + 0.5 halfway in parameter to the
        next one; for closed paths it runs up to n (= back at knot 0)."""
        u, _, _ = self.law.param(np.clip(np.atleast_1d(np.asarray(t, float)), 0, self.duration))
        return self.spline.knot_phase(u)

    def arc_length(self) -> float:
        """Path length in [mm]."""
        return float(self.spline.arc_length().sum())

    def max_speed(self) -> float:
        """Maximum TCP speed [mm/s] (norm; for per-axis limits, the largest axis speed): exact
        for uniform-scale, sampled 16 times per grid interval for the phase-plane laws (which
        hold their limits exactly by construction)."""
        if isinstance(self.law, UniformScale):
            s = (self.spline.max_abs_axis_speed_per_segment().max() if self.limits.per_axis
                 else self.spline.max_speed_per_segment().max())
            return float(s / self.law.k)
        return float(_dense_max(self, 1))

    def max_acceleration(self) -> float:
        """Maximum TCP acceleration [mm/s^2] (norm, or largest axis with per-axis), exact or
        sampled as :meth:`max_speed`."""
        if isinstance(self.law, UniformScale):
            s = (self.spline.max_abs_axis_acceleration_per_segment().max() if self.limits.per_axis
                 else self.spline.max_acceleration_per_segment().max())
            return float(s / self.law.k**2)
        return float(_dense_max(self, 2))

    def to_csv(self, path: str | os.PathLike, rate_hz: float = 1000.0, *, force: bool = False) -> Path:
        """Write the trajectory at ``rate_hz`` with header :data:`TRAJECTORY_COLUMNS`."""
        t, p, v, a = self.sample_rate(rate_hz)
        return write_csv(path, TRAJECTORY_COLUMNS, np.column_stack([t, p, v, a]), force=force,
                         fmt="%.10g")


def sample_times(duration_s: float, rate_hz: float) -> np.ndarray:
    """Controller sample times over a motion: 0, 1/rate, ..., and exactly ``duration_s`` last.

    Raises:
        LimitError: more than :data:`cell.limits.MAX_SAMPLES` samples (``name="rate_hz"``).
    """
    rate_hz = check_number(rate_hz, "rate_hz", positive=True)
    check_samples(duration_s, rate_hz)
    n = int(np.floor(duration_s * rate_hz * (1 + 1e-12)))
    t = np.arange(n + 1, dtype=float)
    t /= rate_hz
    if duration_s - t[-1] > 1e-9 / rate_hz:
        t = np.append(t, duration_s)
    else:
        t[-1] = duration_s
    return t


def _dense_max(traj: Trajectory, order: int, per_interval: int = 16) -> float:
    """Max of |vel| (order 1), |acc| (2) or |jerk| (3) sampled densely within every grid interval
    (the jerk's samples at the intervals' ends are their right limits).

    For phase-plane laws the planner bounds both exactly already; this is the measurement."""
    law = traj.law
    assert isinstance(law, PhasePlane)  # called for phase-plane laws only
    frac = np.linspace(0.0, 1.0, per_interval + 1)
    t = (law.t[:-1, None] + np.diff(law.t)[:, None] * frac).ravel()
    vals = traj.jerk(t) if order == 3 else traj.sample(t)[order]
    return np.abs(vals).max() if traj.limits.per_axis else np.linalg.norm(vals, axis=1).max()


def check_knots(knots, *, closed: bool = False, drop_duplicates: bool = False) -> np.ndarray:
    """Validate knots and return them as an (n, 3) float array.

    Args:
        knots: (n, 3) positions in mm.
        closed: the knots describe a loop (the last knot is followed by the first one).
        drop_duplicates: drop knots equal to their predecessor (with a warning) instead of failing.

    Raises:
        KnotError: wrong shape, too few knots, non-finite values or beyond
            :data:`cell.limits.MAX_COORD_MM`, or consecutive duplicates.
    """
    try:
        k = np.asarray(knots, dtype=float)
    except (TypeError, ValueError):
        raise KnotError("knots must be numbers: an (n, 3) array in mm") from None
    if k.ndim != 2 or k.shape[1] != 3:
        raise KnotError(f"Expected knots of shape (n, 3) in mm, got {k.shape}")
    bad = np.flatnonzero(~np.all(np.isfinite(k), axis=1))
    if len(bad):
        raise KnotError(f"knot {bad[0]} is not finite: {k[bad[0]].tolist()}", int(bad[0]))
    far = np.flatnonzero(np.abs(k).max(axis=1, initial=0.0) > MAX_COORD_MM)
    if len(far):
        i = int(far[0])
        raise KnotError(f"knot {i} has a coordinate of {k[i, np.argmax(np.abs(k[i]))]:.3g} mm, "
                        f"beyond +-{MAX_COORD_MM:g} mm (1 km): knots are in mm, in the robot's "
                        "cell", i)
    scale = max(float(np.ptp(k, axis=0).max()) if len(k) else 0.0, 1e-300)
    nxt = np.roll(k, -1, axis=0) if closed else k[1:]
    dup = np.linalg.norm(nxt - k[: len(nxt)], axis=1) <= 1e-12 * scale
    if dup.any():
        idx = np.flatnonzero(dup)
        if not drop_duplicates:
            j = int(idx[0])
            other = (j + 1) % len(k)
            raise KnotError(f"knots {j} and {other} coincide ({k[j].tolist()}): zero-length "
                            "interval; remove it or pass drop_duplicates=True", other)
        keep = np.ones(len(k), bool)
        keep[(idx + 1) % len(k)] = False
        if not keep.any():
            keep[0] = True
        warnings.warn(f"dropped {int((~keep).sum())} duplicate knot(s) at "
                      f"{((idx + 1) % len(k)).tolist()}", CellWarning, stacklevel=3)
        k = k[keep]
    need = 3 if closed else 2
    if len(k) < need:
        what = " for a closed loop" if closed else ""
        raise KnotError(f"need at least {need} distinct knots{what}, got {len(k)}")
    return k


def plan(knots, *, beta: float = 1.0, v_max: float, a_max: float, timing: str = "uniform-scale",
         closed: str | bool = "open", speed: float | None = None, per_axis: bool = False,
         drop_duplicates: bool = False, grid: int = DEFAULT_GRID,
         joints: JointPath | None = None) -> Trajectory:
    """Plan a task-space trajectory through knots (the paper's method, and beyond).

    Args:
        knots: (n, 3) knot positions in mm.
        beta: knot-time exponent in [0, 1]: 0 uniform, 0.5 centripetal, 1 chordal (Eq. 4).
        v_max: TCP speed limit in [mm/s].
        a_max: TCP acceleration limit in [mm/s^2].
        timing: ``"uniform-scale"`` (paper, Eq. 10-12 corrected), ``"time-optimal"`` or
            ``"constant-speed"``.
        closed: one of :data:`CLOSED_MODES`: ``"open"`` (rest to rest through the knots,
            virtual end points of Eq. 8-9); ``"paper"`` (a loop the paper's way: the first knot
            repeated at the end, rest to rest, with a corner at the seam); ``"periodic"`` (a C1
            loop with periodic control points, starting and stopping at rest at knot 0; not with
            ``uniform-scale``, which cannot bring it to rest). ``False`` and ``True`` are kept
            as aliases of ``"open"`` and ``"periodic"``.
        speed: cruise speed in [mm/s] for ``constant-speed`` (default ``v_max``; at most v_max).
        per_axis: apply the limits to each Cartesian axis instead of the norms.
        drop_duplicates: drop consecutive duplicate knots with a warning instead of failing.
        grid: about how many phase-plane intervals the time-optimal laws use (an integer >= 1).
        joints: the joints along this same path with their velocity and acceleration limits
            (:func:`cell.jointlimits.solve_joint_path` on ``grid_breaks(spline, grid)``): the
            law holds them too (uniform-scale: a larger factor; the phase-plane laws: joint
            constraints in the scan, on the joint path's grid).

    Returns:
        The :class:`Trajectory`.

    Raises:
        KnotError: bad knots (shape, count, non-finite, duplicates), naming the knot, or more
            than the memory limit allows (:func:`cell.limits.check_plan_size`).
        LimitError: a limit, beta, speed or grid that is not a finite number in range, or a law
            that cannot serve the request.
        InputError: unknown timing law or closed mode (LimitError is an InputError too).
    """
    timing = check_choice(timing, "timing", TIMING_LAWS)
    mode = check_choice(_CLOSED_ALIASES.get(closed, closed) if isinstance(closed, bool) else closed,
                        "closed", CLOSED_MODES)
    beta = check_number(beta, "beta", low=0.0, high=1.0)
    limits = Limits(check_number(v_max, "v_max", positive=True),
                    check_number(a_max, "a_max", positive=True), bool(per_axis))
    grid = check_int(grid, "grid", low=1)
    k = check_knots(knots, closed=mode != "open", drop_duplicates=drop_duplicates)
    check_plan_size(len(k), timing)
    if mode == "periodic" and timing == "uniform-scale":
        raise LimitError("timing 'uniform-scale' cannot start and stop at rest on a periodic loop "
                         "(closed='periodic'); use timing='time-optimal' or 'constant-speed', or "
                         "closed='paper' for the paper's rest-to-rest loop", "timing")
    path_knots = np.vstack([k, k[:1]]) if mode == "paper" else k
    cruise = limits.v_max if timing != "constant-speed" or speed is None else speed
    # every mode starts and ends at rest, and the path is at least as long as the knot polygon:
    # a lower bound on the duration, checked before any work
    polygon = float(np.linalg.norm(np.diff(np.vstack([k, k[:1]]) if mode != "open" else k,
                                           axis=0), axis=1).sum())
    boost = np.sqrt(3.0) if per_axis else 1.0  # per-axis limits allow sqrt(3) x the norms
    least = rest_to_rest_s(polygon, boost * cruise, boost * limits.a_max)
    if least > MAX_DURATION_S:
        _too_long(least, polygon, limits, cruise, "at least ")
    spline = CatmullRom.through(path_knots, beta, periodic=mode == "periodic")
    law: UniformScale | PhasePlane
    if timing == "uniform-scale":
        factor, _, _ = uniform_scale_factor(spline, limits, joints=joints)
        law = UniformScale(factor, spline.length_param)
    else:
        if timing == "constant-speed":
            cruise = limits.v_max if speed is None else check_number(speed, "speed", positive=True)
            if cruise > limits.v_max * (1 + 1e-12):
                raise LimitError(f"speed {cruise} mm/s exceeds v_max {limits.v_max} mm/s", "speed", cruise)
            limits_law = Limits(cruise, limits.a_max, limits.per_axis)
        else:
            limits_law = limits
        law = phase_plane(spline, limits_law, grid=grid, joints=joints)
        if mode != "periodic":
            # The grid solution is optimal to within its grid; on near-cusp paths (hairpins) the
            # paper's uniform scaling, also feasible here, can be marginally faster: keep the best.
            factor, _, _ = uniform_scale_factor(spline, limits_law, joints=joints)
            if factor * spline.length_param < law.duration:
                logger.info("uniform scaling beats the %s grid solution (%.6f s < %.6f s): used",
                            timing, factor * spline.length_param, law.duration)
                law = UniformScale(factor, spline.length_param)
    traj = Trajectory(k, spline, law, timing, limits, mode)
    logger.info("planned %d knots (%s, beta=%g, %s%s): %.4f s", len(k), mode, beta, timing,
                "" if joints is None else ", joint limits", traj.duration)
    length = traj.arc_length()
    if not traj.duration <= MAX_DURATION_S:
        _too_long(traj.duration, length, limits, cruise, "")
    ideal = rest_to_rest_s(length, boost * cruise, boost * limits.a_max)
    if joints is None and traj.duration > ABSURD_FACTOR * ideal:  # joints: the re-timing says
        warnings.warn(_why_slow(traj, length, ideal), CellWarning, stacklevel=2)
    return traj


ABSURD_FACTOR = 20.0
"""``plan`` warns when a trajectory takes over this many times the rest-to-rest time of a straight
line of the path's length at the same limits (a sole's rim: 1.2-6x, see tests/test_planner.py)."""


def _too_long(duration: float, length: float, limits: Limits, cruise: float, bound: str):
    name = "v_max" if length / cruise >= 0.5 * duration else "a_max"
    raise LimitError(f"the plan would take {bound}{duration:.3g} s for a {length:.4g} mm path: "
                     f"limits {cruise:g} mm/s and {limits.a_max:g} mm/s^2 are too small for it "
                     f"(at most {MAX_DURATION_S:g} s, cell.limits.MAX_DURATION_S)", name,
                     cruise if name == "v_max" else limits.a_max)


def _why_slow(traj: Trajectory, length: float, ideal: float) -> str:
    """One line: how long the plan takes against a straight line's time, and why."""
    sp, lim = traj.spline, traj.limits
    gaps = np.linalg.norm(np.diff(sp(sp.params), axis=0), axis=1)
    if isinstance(traj.law, UniformScale):  # the segment that sets the one time scale
        vel = sp.max_speed_per_segment() / lim.v_max
        acc = np.sqrt(sp.max_acceleration_per_segment() / lim.a_max)
        i = int(np.argmax(np.maximum(vel, acc)))
        why = (f"uniform-scale runs the whole path at the pace of its hardest point, the "
               f"{'acceleration' if acc[i] >= vel[i] else 'speed'} peak between knots")
    else:  # the segment where the time goes
        dwell = np.diff(traj.knot_times)
        i = int(np.argmax(dwell))
        why = (f"{dwell[i]:.4g} s of it go between knots")
    n = len(traj.knots)
    chords = np.diff(np.vstack([traj.knots, traj.knots[:1]]) if traj.closed != "open"
                     else traj.knots, axis=0)
    chords /= np.linalg.norm(chords, axis=1, keepdims=True)
    turn = np.degrees(np.arccos(np.clip(np.sum(chords * np.roll(chords, 1, axis=0), axis=1),
                                        -1.0, 1.0)))  # at each knot
    if traj.closed == "open":
        turn[0] = 0.0
    j = int(np.argmax(turn))
    back = f"; the knots turn back by {turn[j]:.0f} deg at knot {j}" if turn[j] > 150 else ""
    return (f"the plan takes {traj.duration:.4g} s for a {length:.4g} mm path (mean "
            f"{length / traj.duration:.3g} mm/s), {traj.duration / ideal:.0f}x the "
            f"{ideal:.3g} s of a straight line at these limits: {why} {i % n} and {(i + 1) % n} "
            f"({gaps[i]:.2g} mm apart; median spacing {np.median(gaps):.2g} mm){back}")


def plot_trajectory(traj: Trajectory, path: str | os.PathLike, *, rate_hz: float = 1000.0,
                    title: str | None = None, force: bool = False) -> Path:
    """Save a PNG: the path seen from above with the knots numbered, speed and acceleration
    against time with the limits drawn, and the jerk with the acceleration's steps at the knots
    (where the jerk is a Dirac) marked."""
    from .plots import figure, save_figure

    t, p, v, a = traj.sample_rate(rate_hz)
    jerk = traj.jerk(t)
    fig, ax = figure(1, 4, figsize=(20, 4.2))
    ax[0].plot(p[:, 0], p[:, 1], "-", lw=1.2, label="path")
    k = traj.knots
    ax[0].plot(k[:, 0], k[:, 1], "o", ms=4, mfc="none", label="knots")
    if len(k) <= 60:
        for i, q in enumerate(k):
            ax[0].annotate(str(i + 1), q[:2], textcoords="offset points", xytext=(4, 4), fontsize=8)
    ax[0].set_aspect("equal", adjustable="datalim")
    ax[0].set(xlabel="x [mm]", ylabel="y [mm]", title="path (top view)")
    ax[0].legend(fontsize=8)
    norm = (lambda q: np.abs(q).max(axis=1)) if traj.limits.per_axis else \
        (lambda q: np.linalg.norm(q, axis=1))
    kind = "largest axis" if traj.limits.per_axis else "norm"
    ax[1].plot(t, norm(v), lw=1.2)
    ax[1].axhline(traj.limits.v_max, color="r", ls="--", lw=0.8, label="v_max")
    ax[1].set(xlabel="t [s]", ylabel=f"speed ({kind}) [mm/s]", title="TCP speed")
    ax[2].plot(t, norm(a), lw=1.2)
    ax[2].axhline(traj.limits.a_max, color="r", ls="--", lw=0.8, label="a_max")
    ax[2].set(xlabel="t [s]", ylabel=f"acceleration ({kind}) [mm/s²]", title="TCP acceleration")
    ax[3].plot(t, norm(jerk), lw=1.0, label=f"between steps, max {traj.max_jerk():.3g}")
    steps = traj.acceleration_steps()
    k = steps.at_knot
    if k.any():
        twin = ax[3].twinx()
        twin.plot(steps.t_s[k], steps.magnitude_mm_s2[k], "rv", ms=3,
                  label=f"acceleration step at a knot, max {steps.max_at_knots():.3g} mm/s²")
        twin.set_ylabel("acceleration step at a knot [mm/s²]", color="r")
        twin.legend(fontsize=7, loc="upper left")
    ax[3].set(xlabel="t [s]", ylabel=f"jerk ({kind}) [mm/s³]", title="TCP jerk")
    for axis in ax[1:]:
        for tk in traj.knot_times:
            axis.axvline(tk, color="0.85", lw=0.5, zorder=0)
        axis.legend(fontsize=8)
    fig.suptitle(title or f"{traj.timing}, beta={traj.beta:g}, {len(traj.knots)} knots, "
                 f"T={traj.duration:.3f} s")
    return save_figure(fig, path, force=force)
