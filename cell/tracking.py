"""Conveyor tracking: the arm glues a sole on the moving belt, following the encoder.

The glue path is planned in the belt frame as in a stop-and-go cycle. While the belt runs, the
controller knows the belt only through its encoder, whose readings arrive late and noisy; it
estimates the belt's travel *now* from them (feed-forward: the latest reading plus the encoder's
velocity times the reading's age) and commands the planned path shifted by that estimate::

    TCP target (world) = path (belt frame) + (E_hat(t), 0, 0)

The sole body really moves in PyBullet (the belt is moved to its true travel E(t) at every
physics step), so the droplets land on a moving part and the bead, measured in the sole frame,
shows what the estimate's error E_hat - E did.

Timeline of one tracked cycle (``t`` from 0 at the start of execution): the arm first holds the
path's start point on the moving belt for ``sync_s`` (valve closed: the servos catch up with the
belt), then runs the plan with the valve open. The start is scheduled (:func:`schedule`) so that
the whole path, moving with the belt, stays inside the arm's tracking window: the world x range
where the arm reaches the nozzle-down poses, probed with the IK (:func:`probe_window`) or given.
A belt too fast for the window stops the run before execution (:class:`~cell.errors.LimitError`
naming the largest feasible belt speed).

Units: mm, s; world frame unless said (belt frame: world minus the encoder along x). This module
imports numpy only at module level (the CLI builds its options from :class:`TrackingSettings`).
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .checks import check_array, check_number
from .errors import InputError, LimitError, ReachError

if TYPE_CHECKING:
    from .conveyor import Conveyor, ConveyorConfig

__all__ = ["MODES", "TrackingSettings", "EncoderModel", "BeltMotion", "BeltTrajectory",
           "path_span_mm", "schedule", "max_belt_speed", "probe_window", "start_posture",
           "limit_tilt", "sweep", "TrackedCycle", "tilt_warning", "plan_tracking",
           "check_not_retimed", "execute_tracking"]

logger = logging.getLogger(__name__)

MODES = ("stop-and-go", "tracking")
"""How a cell glues: the belt stops the sole at the station, or the arm tracks the moving belt."""


@dataclass(frozen=True)
class TrackingSettings:
    """Settings of conveyor tracking (used when ``RunSettings.mode == "tracking"``).

    Attributes:
        latency_s: age of an encoder reading when the controller gets it, in [s].
        encoder_rate_hz: encoder readings per second in [Hz].
        encoder_noise_mm: standard deviation of a reading's noise in [mm].
        encoder_resolution_mm: a reading is a whole number of these counts, in [mm] (0: none).
        feedforward: compensate the latency with the encoder's velocity (off: the controller
            uses the latest reading as it is, and lags by ``speed * latency``).
        velocity_window_s: the encoder's velocity and position are a straight-line fit over the
            readings of this last stretch of time, in [s].
        belt_jitter: the belt's speed jitters while the arm tracks it (the conveyor's
            ``jitter_frac``, ``jitter_tau_s``).
        sync_s: the arm holds the path's start on the moving belt this long before the valve
            opens, in [s].
        window_mm: (lo, hi) world x range in [mm] the TCP may work in along the belt; None:
            probed from the arm's IK (:func:`probe_window`).
        window_margin_mm: the probed window is narrowed by this much at each end, in [mm]
            (the path's own tilts and lateral spread).
        max_tilt_deg: the nozzle leans at most this far from vertical across the path, in
            [deg] (:func:`limit_tilt`): a tracked cycle cannot be slowed down for its joints.
    """

    latency_s: float = 0.010
    encoder_rate_hz: float = 1000.0
    encoder_noise_mm: float = 0.02
    encoder_resolution_mm: float = 0.01
    feedforward: bool = True
    velocity_window_s: float = 0.02
    belt_jitter: bool = True
    sync_s: float = 0.2
    window_mm: tuple[float, float] | None = None
    window_margin_mm: float = 20.0
    # A cupped sole puts its glue path on the lip's inner slope, 25-45 deg off vertical; a nozzle
    # normal to it swings its axis by twice that around heel and toe, so the wrist needs 1.2-2.2x
    # its velocity limits at the station and 1.7-5.0x on the belt at 100 mm/s (the sole drifts
    # toward the wrist's singularity downstream). At 15 deg the same parts need 0.55-0.78x on the
    # belt; flat soles (at most 13 deg) are not touched (measured on the line's seeds 0 and 3
    # on arm6 with unsmoothed frames; on the Indy7 with joints.max_tilt_deg = 20, the EU 46
    # sole needs 0.83x on the belt without this cap, 0.52x with it: a margin for the belt).
    max_tilt_deg: float = 15.0

    def __post_init__(self):
        check_number(self.latency_s, "tracking.latency_s", low=0.0, high=1.0)
        check_number(self.encoder_rate_hz, "tracking.encoder_rate_hz", low=10.0, high=1e5)
        check_number(self.encoder_noise_mm, "tracking.encoder_noise_mm", low=0.0, high=10.0)
        check_number(self.encoder_resolution_mm, "tracking.encoder_resolution_mm", low=0.0,
                     high=10.0)
        check_number(self.velocity_window_s, "tracking.velocity_window_s", positive=True, high=1.0)
        check_number(self.sync_s, "tracking.sync_s", low=0.0, high=5.0)
        check_number(self.window_margin_mm, "tracking.window_margin_mm", low=0.0, high=500.0)
        check_number(self.max_tilt_deg, "tracking.max_tilt_deg", low=0.0, high=90.0)
        for name in ("feedforward", "belt_jitter"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"tracking.{name} must be True or False, got "
                                 f"{getattr(self, name)!r}")
        if self.window_mm is not None:
            w = check_array(self.window_mm, "tracking.window_mm", (2,))
            if not w[0] < w[1]:
                raise InputError(f"tracking.window_mm must be (lo, hi) with lo < hi, got "
                                 f"{tuple(w.tolist())}")
            object.__setattr__(self, "window_mm", (float(w[0]), float(w[1])))
        if self.velocity_window_s * self.encoder_rate_hz < 2:
            raise InputError("tracking.velocity_window_s must span at least 2 encoder readings")


# -- the encoder and the controller's estimate ----------------------------------------------------
@dataclass(frozen=True)
class EncoderModel:
    """What the controller believes the belt's travel is, from late, noisy encoder readings.

    Readings come at ``encoder_rate_hz``, each the true travel plus Gaussian noise, rounded to
    whole counts, and reach the controller ``latency_s`` later. At a control instant ``t`` the
    controller fits a straight line to the readings of the last ``velocity_window_s`` it has
    received and evaluates it at ``t`` (feed-forward) or takes the latest reading (without).
    """

    settings: TrackingSettings

    def estimate(self, t_s, true_t_s, true_mm, rng: np.random.Generator
                 ) -> tuple[np.ndarray, np.ndarray]:
        """The controller's belt travel and belt speed at control times ``t_s``.

        Args:
            t_s: (K,) ascending control times in [s].
            true_t_s, true_mm: (M,) the belt's true travel in [mm] at ascending times in [s],
                from at least ``latency_s + velocity_window_s`` before ``t_s[0]``.
            rng: the readings' noise.

        Returns:
            ((K,) estimated travel in [mm], (K,) estimated speed in [mm/s]).
        """
        s = self.settings
        t = np.asarray(t_s, dtype=float)
        dt = 1.0 / s.encoder_rate_hz
        w = max(2, int(round(s.velocity_window_s * s.encoder_rate_hz)))
        k0 = math.floor((t[0] - s.latency_s) / dt) - w
        if k0 * dt < true_t_s[0] - 1e-9:
            raise InputError(f"the belt's history starts at {true_t_s[0]:.3f} s; the encoder "
                             f"needs it from {k0 * dt:.3f} s")
        k1 = math.floor((t[-1] - s.latency_s) / dt + 1e-9)
        tk = np.arange(k0, k1 + 1) * dt
        r = np.interp(tk, true_t_s, true_mm) + s.encoder_noise_mm * rng.standard_normal(len(tk))
        if s.encoder_resolution_mm > 0:
            r = np.round(r / s.encoder_resolution_mm) * s.encoder_resolution_mm
        # the latest reading received at t: index j (readings k0 + j, taken at tk[j])
        j = np.floor((t - s.latency_s) / dt + 1e-9).astype(np.int64) - k0
        # least-squares line over readings j-w+1 .. j: slope and mean from running sums
        x = np.arange(w) - (w - 1) / 2.0  # centred sample offsets
        mean = np.convolve(r, np.full(w, 1.0 / w), "valid")      # window ending at w-1 .. end
        slope = np.convolve(r, x[::-1] / (x @ x), "valid") / dt  # [mm/s]
        i = j - (w - 1)
        centre_t = tk[j] - (w - 1) / 2.0 * dt
        if not s.feedforward:  # the latest reading as it is (the speed still syncs the glue)
            return r[j], slope[i]
        return mean[i] + slope[i] * (t - centre_t), slope[i]


@dataclass(frozen=True, eq=False)
class BeltMotion:
    """The belt during one tracked cycle, on the execution's time axis (t = 0 at its start).

    Attributes:
        t_s: (K,) control times in [s] (the joint trajectory's).
        true_mm: (K,) the encoder's true travel at ``t_s`` (where the sole really is), mm.
        estimate_mm: (K,) the controller's estimate of it, mm.
        speed_estimate_mm_s: (K,) the controller's estimate of the belt speed in [mm/s].
        start_encoder_mm: the true travel at t = 0 (scheduled), mm.
        window_mm: (2,) the tracking window used, world x in [mm].
        sync_s: the lead-in before the valve opens, [s].
        max_speed_mm_s: the fastest belt that would keep the path inside the window, [mm/s].
    """

    t_s: np.ndarray
    true_mm: np.ndarray
    estimate_mm: np.ndarray
    speed_estimate_mm_s: np.ndarray
    start_encoder_mm: float
    window_mm: np.ndarray
    sync_s: float
    max_speed_mm_s: float

    @property
    def estimate_error_mm(self) -> np.ndarray:
        """(K,) estimate - truth, mm: the sole-frame error the arm inherits along x."""
        return self.estimate_mm - self.true_mm

    def summary(self) -> dict:
        e = np.abs(self.estimate_error_mm)
        return {"start_encoder_mm": self.start_encoder_mm, "window_mm": self.window_mm.tolist(),
                "sync_s": self.sync_s, "max_belt_speed_mm_s": self.max_speed_mm_s,
                "encoder_error_mean_mm": float(e.mean()), "encoder_error_max_mm": float(e.max()),
                "belt_travel_mm": float(self.true_mm[-1] - self.true_mm[0])}


class BeltTrajectory:
    """A trajectory planned in the belt frame, composed with the belt's estimated motion.

    It answers what :func:`cell.cellrun.stage_ik` asks of a trajectory (``duration``,
    ``times``, ``sample``, ``knot_phase``) on the execution's time axis: the plan's start held
    for ``sync_s``, then the plan, every position shifted along x by ``estimate - ref``.

    Args:
        traj: the plan (a :class:`cell.planner.Trajectory`), in the belt frame shifted by
            ``ref_mm`` along x (the station's frame of a stop-and-go cycle).
        motion: the belt (its ``t_s`` must be ``times(rate_hz)``).
        ref_mm: the encoder reading at which the plan's frame is the world frame, mm.
    """

    def __init__(self, traj, motion: BeltMotion, ref_mm: float):
        self.plan, self.motion, self.ref_mm = traj, motion, float(ref_mm)

    @property
    def duration(self) -> float:
        return float(self.plan.duration + self.motion.sync_s)

    def times(self, rate_hz: float) -> np.ndarray:
        return _lead_in_times(self.plan.times(rate_hz), self.motion.sync_s, rate_hz)

    def sample(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        tau = np.clip(t - self.motion.sync_s, 0.0, None)
        pos, vel, acc = self.plan.sample(tau)
        pos = pos.copy()
        pos[:, 0] += np.interp(t, self.motion.t_s, self.motion.estimate_mm) - self.ref_mm
        vel = vel.copy()
        vel[:, 0] += np.interp(t, self.motion.t_s, self.motion.speed_estimate_mm_s)
        return pos, vel, acc

    def knot_phase(self, t) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        return self.plan.knot_phase(np.clip(t - self.motion.sync_s, 0.0, None))

    def arc_length(self) -> float:
        """Length of the planned path in [mm] (relative to the belt)."""
        return self.plan.arc_length()


def _lead_in_times(plan_t: np.ndarray, sync_s: float, rate_hz: float) -> np.ndarray:
    """Control times of a cycle: ``sync_s`` of lead-in at ``rate_hz``, then the plan's times."""
    n = int(round(sync_s * rate_hz))
    return np.concatenate([np.arange(n) / rate_hz, n / rate_hz + plan_t])


# -- scheduling in the window -------------------------------------------------------------------
def path_span_mm(path_x_mm, t_s, speed_mm_s: float) -> tuple[float, float]:
    """(min, max) of ``path_x + speed * t``: where a belt-frame path at times ``t_s`` runs in the
    world, relative to the encoder at t = 0, on a belt at constant ``speed_mm_s``."""
    f = np.asarray(path_x_mm, dtype=float) + speed_mm_s * np.asarray(t_s, dtype=float)
    return float(f.min()), float(f.max())


def schedule(path_x_mm, t_s, speed_mm_s: float, window_mm, centre_mm: float | None = None
             ) -> float:
    """The encoder reading at t = 0 that keeps the moving path in the window, its sweep
    centred on ``centre_mm`` as far as the window allows.

    Args:
        path_x_mm: (K,) the path's x in the belt frame (encoder 0), mm.
        t_s: (K,) when each sample is reached, [s] from the start.
        speed_mm_s: the belt's speed in [mm/s].
        window_mm: (lo, hi), world x in [mm].
        centre_mm: where the sweep should be centred, world x in [mm]; default the window's
            centre (equal room at both ends).

    Returns:
        E0 in [mm]: with the encoder at ``E0 + speed * t`` the path stays within the window.

    Raises:
        LimitError: the moving path is longer than the window (``name="speed_mm_s"``, ``value``
            the largest feasible speed; see :func:`max_belt_speed`).
    """
    lo, hi = float(window_mm[0]), float(window_mm[1])
    a, b = path_span_mm(path_x_mm, t_s, speed_mm_s)
    if b - a > hi - lo:
        v = max_belt_speed(path_x_mm, t_s, window_mm)
        raise LimitError(f"belt speed {speed_mm_s:g} mm/s is too fast for the tracking window "
                         f"x = {lo:.0f} .. {hi:.0f} mm: the glue path would sweep {b - a:.0f} mm "
                         f"of it; the largest feasible belt speed is {v:.1f} mm/s",
                         "speed_mm_s", v)
    want = 0.5 * (lo + hi) if centre_mm is None else float(centre_mm)
    return float(np.clip(want - 0.5 * (a + b), lo - a, hi - b))


def max_belt_speed(path_x_mm, t_s, window_mm, *, tol_mm_s: float = 0.05) -> float:
    """The largest belt speed in [mm/s] at which the moving path fits the window (0 if it does
    not fit even at standstill). The swept length is convex in the speed: bisection."""
    width = float(window_mm[1] - window_mm[0])
    sweep = lambda v: np.subtract(*path_span_mm(path_x_mm, t_s, v)[::-1])  # noqa: E731
    if sweep(0.0) > width:
        return 0.0
    hi = 1.0
    while sweep(hi) <= width and hi < 1e6:
        hi *= 2.0
    lo = 0.0
    while hi - lo > tol_mm_s:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if sweep(mid) <= width else (lo, mid)
    return lo


def probe_window(settings, y_mm, z_mm: float, x_from_mm: float,
                 step_mm: float = 5.0) -> tuple[float, float]:
    """The world x range where the arm reaches nozzle-down poses at the given heights and
    lateral offsets: straight lines of IK samples from ``x_from_mm`` outward until the IK fails.

    Args:
        settings: the run's settings (``layout`` and ``robot`` say which arm stands where).
        y_mm: lateral offsets to probe at (e.g. the path's extremes), world y in [mm].
        z_mm: TCP height in [mm].
        x_from_mm: a world x the arm reaches at every ``y_mm`` (e.g. the station).
        step_mm: spacing of the probe's samples in [mm].

    Returns:
        (lo, hi): the last reached x on each side (the tightest over ``y_mm``), world, mm.
    """
    return _probe_window(settings.layout, settings.robot, tuple(float(y) for y in y_mm),
                         float(z_mm), float(x_from_mm), float(step_mm))


def _station_arm(world, layout, robot):
    from .station import load_profile

    return load_profile(world, robot, layout)


@functools.lru_cache(maxsize=32)
def _probe_window(layout, robot, ys, z, x0, step):
    from .ik import solve_ik
    from .toolframes import nozzle_down
    from .world import World

    lo, hi = -math.inf, math.inf
    with World() as world:
        arm = _station_arm(world, layout, robot)
        for y in ys:
            for sign in (-1.0, 1.0):
                xs = x0 + sign * np.arange(0.0, 2000.0, step)
                p = np.column_stack([xs, np.full_like(xs, y), np.full_like(xs, z)])
                inside = np.linalg.norm(p - arm.shoulder_mm, axis=1) <= arm.reach_mm
                n = int(np.argmin(inside)) if not inside.all() else len(p)
                xs, p = xs[:n], p[:n]  # the IK's pre-check would refuse the rest at once
                try:  # 1 s between samples: no joint-velocity limit in the way
                    solve_ik(arm, p, nozzle_down(len(p)), t_s=np.arange(len(p), dtype=float))
                    last = xs[-1]
                except ReachError as exc:
                    if not exc.index:
                        raise
                    last = xs[exc.index - 1]
                lo, hi = (max(lo, last), hi) if sign < 0 else (lo, min(hi, last))
    logger.info("tracking window probed: x = %.0f .. %.0f mm", lo, hi)
    return float(lo), float(hi)


def start_posture(settings, position_mm, rotation, *, step_mm: float = 5.0) -> np.ndarray:
    """Joint values that reach a TCP pose on the arm's usual branch: the IK followed along a
    straight line from the station's centre (nozzle down) to the pose.

    The IK of a cycle seeds its first sample from the arm's home; far up- or downstream along
    the belt that seed leads nowhere, while the pose itself is reached by continuation.

    Args:
        settings: the run's settings (``layout``, ``robot``).
        position_mm: (3,) the TCP target, world frame, mm.
        rotation: (3, 3) its rotation.
        step_mm: spacing of the line's samples in [mm].

    Returns:
        (dof,) joint values in [rad].
    """
    from scipy.spatial.transform import Rotation, Slerp

    from .ik import solve_ik
    from .toolframes import nozzle_down
    from .world import World

    p1 = check_array(position_mm, "position_mm", (3,))
    r1 = check_array(rotation, "rotation", (3, 3))
    p0 = np.array([settings.layout.station_x_mm, p1[1], p1[2]])
    n = max(2, int(math.ceil(np.linalg.norm(p1 - p0) / step_mm)) + 1)
    u = np.linspace(0.0, 1.0, n)
    rot = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([nozzle_down(1)[0], r1])))(u)
    with World() as world:
        arm = _station_arm(world, settings.layout, settings.robot)
        jt = solve_ik(arm, p0 + u[:, None] * (p1 - p0), rot.as_matrix(),
                      t_s=np.arange(n, dtype=float))
    return jt.q_rad[-1]


# -- the tracked cycle ------------------------------------------------------------------------------
def _belt_truth(conveyor: ConveyorConfig, t_s, jitter: bool, rng: np.random.Generator
                ) -> np.ndarray:
    """Belt travel in [mm] at times ``t_s`` (ascending, from any t0), 0 at the first."""
    t = np.asarray(t_s, dtype=float)
    cfg = dataclasses.replace(conveyor, stops=())
    return cfg.travel_mm(t - t[0], rng=rng if jitter else None)


def limit_tilt(knots, max_deg: float):
    """Knots whose normals lean at most ``max_deg`` across the path from vertical (+z).

    Each normal turns about its knot's tangent (it stays orthogonal to it), so the lean *along*
    the path, its slope, is kept; the nozzle, normal to the knots, then swings at most
    ``2 * max_deg`` around heel and toe.

    Args:
        knots: :class:`cell.knots.Knots` (any frame whose +z is up).
        max_deg: the largest lean across the path in [deg].

    Returns:
        (the knots, how many of them were turned).
    """
    t, n = knots.tangents, knots.normals
    up = np.array([0.0, 0.0, 1.0]) - t[:, 2:3] * t  # vertical, made orthogonal to the tangent
    up /= np.linalg.norm(up, axis=1, keepdims=True)  # a sole's path never runs vertically
    side = np.cross(t, up)
    lean = np.arctan2(np.einsum("ij,ij->i", n, side), np.einsum("ij,ij->i", n, up))
    cap = math.radians(check_number(max_deg, "max_deg", low=0.0, high=90.0))
    turned = np.abs(lean) > cap + 1e-9
    if not turned.any():
        return knots, 0
    a = np.clip(lean, -cap, cap)[:, None]
    normals = np.where(turned[:, None], np.cos(a) * up + np.sin(a) * side, n)
    return dataclasses.replace(knots, normals=normals), int(turned.sum())


def sweep(settings, traj, ref_mm: float, window_mm=None
          ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """What a tracked cycle must fit into the window: its control times, where its path runs
    along the belt at them, and the window.

    Args:
        settings: the run's settings (``tracking``, ``rate_hz``, ``standoff_mm``, ``layout``,
            ``robot``).
        traj: the plan, in the belt frame shifted by ``ref_mm`` (the station's frame).
        ref_mm: the encoder reading at which the plan's frame is the world frame, mm.
        window_mm: (lo, hi) world x in [mm]; default ``settings.tracking.window_mm`` or probed
            (:func:`probe_window`, narrowed by ``window_margin_mm``).

    Returns:
        ((K,) times in [s] from the start, the lead-in's first; (K,) the path's x in the belt
        frame at them, mm; (2,) the window, world x in [mm]).
    """
    s, tr = settings, settings.tracking
    t_plan = traj.times(s.rate_hz)
    pos = traj.sample(t_plan)[0]
    if window_mm is None:
        window_mm = tr.window_mm
    if window_mm is None:
        ys = np.linspace(pos[:, 1].min(), pos[:, 1].max(), 5)  # reach is not monotone in y
        lo, hi = probe_window(s, ys, float(pos[:, 2].mean() + s.standoff_mm),
                              s.layout.station_x_mm)
        window_mm = (lo + tr.window_margin_mm, hi - tr.window_margin_mm)
    t = _lead_in_times(t_plan, tr.sync_s, s.rate_hz)
    path_x = np.concatenate([np.full(len(t) - len(t_plan), pos[0, 0]), pos[:, 0]]) - ref_mm
    return t, path_x, np.asarray(window_mm, dtype=float)


@dataclass(frozen=True, eq=False)
class TrackedCycle:
    """A tracked cycle, scheduled and composed with the belt: what the IK takes.

    Attributes:
        trajectory: the plan composed with the belt's estimated motion
            (:class:`BeltTrajectory`, for :func:`cell.cellrun.stage_ik`).
        motion: the belt during the cycle.
        settings: the run's settings with the arm's home at the tracked start (the IK's seed,
            :func:`start_posture`).
        knots: the knots (world frame) with the nozzle's tilt limited (:func:`limit_tilt`).
        tilt_limited: how many knots had their tilt limited.
    """

    trajectory: BeltTrajectory
    motion: BeltMotion
    settings: Any
    knots: Any
    tilt_limited: int

    def summary(self) -> dict:
        return {**self.motion.summary(), "max_tilt_deg": self.settings.tracking.max_tilt_deg,
                "tilt_limited_knots": self.tilt_limited}


def tilt_warning(summary: dict) -> str:
    """The report's line about a tracked cycle's limited tilt (``summary``: its
    :meth:`TrackedCycle.summary`)."""
    return (f"tracking: the nozzle's tilt across the path was limited to "
            f"{summary['max_tilt_deg']:g} deg at {summary['tilt_limited_knots']} knots (the "
            f"surface leans more there): a tracked cycle cannot slow down for its joints")


def plan_tracking(settings, traj, ref_mm: float, knots, *, rng: np.random.Generator,
                  window_mm=None, start_encoder_mm: float | None = None) -> TrackedCycle:
    """Schedule a tracked cycle and compose its path with the belt's estimated motion.

    Args:
        settings: the run's :class:`~cell.cellrun.RunSettings` (``conveyor``, ``tracking``,
            ``rate_hz``, ``standoff_mm``, ``layout``, ``robot``).
        traj: the plan, in the belt frame shifted by ``ref_mm`` (the station's frame).
        ref_mm: the encoder reading at which the plan's frame is the world frame, mm.
        knots: the knots the plan passes, world frame at ``ref_mm`` (their frames orient the
            nozzle).
        rng: the belt's jitter and the encoder's noise.
        window_mm: (lo, hi) world x in [mm]; default ``settings.tracking.window_mm`` or probed.
        start_encoder_mm: the encoder reading at t = 0 when the caller scheduled it (a line);
            default: :func:`schedule` centres the sweep on the station.

    Returns:
        TrackedCycle.

    Raises:
        LimitError: the belt is too fast for the window (``value``: the largest feasible speed).
    """
    from .toolframes import offset_along_tool, tool_rotations

    s, tr = settings, settings.tracking
    t, path_x, window = sweep(s, traj, ref_mm, window_mm)
    try:
        e0 = schedule(path_x, t, s.conveyor.speed_mm_s, window, centre_mm=s.layout.station_x_mm)
    except LimitError as exc:
        exc.name = "conveyor.speed_mm_s"
        raise
    if start_encoder_mm is not None:
        e0 = check_number(start_encoder_mm, "start_encoder_mm")
    vmax = max_belt_speed(path_x, t, window)
    # the belt's history from before the encoder's first needed reading
    pre = tr.latency_s + tr.velocity_window_s + 2.0 / tr.encoder_rate_hz
    dt = min(1.0 / tr.encoder_rate_hz, 1.0 / s.rate_hz)
    n_pre = int(math.ceil(pre / dt))
    tg = np.concatenate([(np.arange(-n_pre, 0)) * dt, t])
    rng_belt, rng_enc = (np.random.default_rng(x) for x in rng.spawn(2))
    travel = _belt_truth(s.conveyor, tg, tr.belt_jitter, rng_belt)
    travel += e0 - travel[n_pre]  # E(0) = E0, as scheduled
    est, speed = EncoderModel(tr).estimate(t, tg, travel, rng_enc)
    motion = BeltMotion(t, travel[n_pre:], est, speed, float(e0), window, tr.sync_s, vmax)
    logger.info("tracking: start at encoder %.1f mm, window %.0f .. %.0f mm, largest belt "
                "speed %.0f mm/s, encoder estimate error mean %.3f mm", e0, *window, vmax,
                float(np.abs(motion.estimate_error_mm).mean()))
    moving = BeltTrajectory(traj, motion, ref_mm)
    limited, n_limited = limit_tilt(knots, tr.max_tilt_deg)
    rot0 = tool_rotations(limited.normals, limited.tangents, moving.knot_phase([0.0]),
                          tilt_deg=s.tilt_deg, lead_deg=s.lead_deg)
    home = start_posture(s, offset_along_tool(moving.sample([0.0])[0], rot0, s.standoff_mm)[0],
                         rot0[0])
    seeded = dataclasses.replace(s, robot=dataclasses.replace(s.robot, home_rad=tuple(home)))
    return TrackedCycle(moving, motion, seeded, limited, n_limited)


def check_not_retimed(joints) -> None:
    """A tracked cycle cannot be slowed down (the belt does not wait): refuse a joint trajectory
    the IK had to re-time for the joints' velocity limits.

    Raises:
        LimitError: ``name="speed_mm_s"``, ``value`` the slow-down factor.
    """
    if joints.slowed:
        raise LimitError(f"the tracked path needs the joints {joints.slowdown:.2f}x faster than "
                         "their limits allow; glue slower (--speed), run the belt slower or "
                         "lean the nozzle less (--tracking-max-tilt)", "speed_mm_s", joints.slowdown)


def _dispenser_class():
    from .dispenser import Dispenser

    class BeltDispenser(Dispenser):
        """A dispenser whose speed-synchronised flow follows the nozzle's speed relative to the
        belt (what the controller synchronises to); droplets still inherit its world velocity."""

        relative_speed_mm_s = 0.0

        def flow_mm3_s(self, tcp_speed_mm_s: float) -> float:
            return super().flow_mm3_s(self.relative_speed_mm_s)

    return BeltDispenser


def execute_tracking(world, settings, arm, joints, path_length_mm: float, conveyor: Conveyor,
                     motion: BeltMotion, targets, rng: np.random.Generator, *,
                     realtime: bool = False) -> tuple[Any, Any]:
    """Run a tracked cycle: at every physics step the belt (and the soles on it) moves to its
    true travel, then the dispenser flies the glue, its valve open after the lead-in.

    Returns:
        (TrackingLog, Deposit), as :func:`cell.cellrun.stage_execute`.
    """
    from .execute import execute

    glue = dataclasses.replace(settings.glue, nominal_speed_mm_s=settings.speed_mm_s)
    disp = _dispenser_class()(world, glue, target_bodies=list(targets), rng=rng,
                              duration_s=joints.duration, path_length_mm=path_length_mm)
    t_k, e_k, v_k, sync = motion.t_s, motion.true_mm, motion.speed_estimate_mm_s, motion.sync_s

    def on_step(i, t_s, pos, rot, vel):
        conveyor.move_to(float(np.interp(t_s, t_k, e_k)))
        vb = float(np.interp(t_s, t_k, v_k))
        disp.relative_speed_mm_s = math.hypot(vel[0] - vb, vel[1], vel[2])
        disp.step(t_s, pos, np.asarray(rot)[:, 2], vel, on=t_s > sync)

    log = execute(world, arm, joints, on_step=on_step, realtime=realtime,
                  position_gain_1_s=settings.robot.position_gain_1_s,
                  velocity_gain=settings.robot.velocity_gain)
    return log, disp.finish()
