"""The glue dispenser: droplets emitted at a flow rate, flown ballistically, landed by swept rays.

The dispenser turns a volumetric flow into droplets of a fixed volume (the fraction of a droplet
is carried from step to step, so the emitted volume is exact to within one droplet at any time,
and droplets leave at their exact instants inside a step). Each droplet leaves the nozzle orifice
with the exit speed inside a cone about the nozzle axis, plus the nozzle's own velocity, and then
flies under gravity only (no drag), integrated exactly in closed form. Contact is found against
the PyBullet world itself: at every step one batched :meth:`cell.world.World.ray_test` is cast
from each flying droplet's previous position to its new one. A droplet sticks where its ray first
hits a target body (the sole); a hit on any other body (belt, robot) or a fall below the floor or
a flight longer than the limit is a miss. Contact is looked for from ``exit_offset_mm`` out of
the orifice on: rays starting on the nozzle's tip face were seen to hit the nozzle.

Why rays and not bodies: droplets as PyBullet spheres tunnel through the sole's triangle mesh and
cost a body each (see issue 5 and ``benchmarks/bench_dispenser.py``: all of a burst tunnelled,
at about 0.5 % of the swept rays' droplets per second); rays cannot tunnel. A droplet moves by
``v * dt`` (about 1 mm at 1 m/s and 1 ms) per ray, so the chord of the parabola differs from it
by at most ``|g| dt**2 / 8`` (1.2e-3 mm at 1 ms). Per step only a few droplets are emitted and a
few dozen fly, so the per-droplet loops are small numba functions (about 1 us a call, where the
same work in numpy costs about 20 calls of about 1 us); the ray test is most of the time.

Dispensing physics (:class:`GlueConfig`, all off in the ``ideal`` preset, the default): the
valve opens and closes some milliseconds after it is told to, the flow follows its set-point
through a first-order lag (the line's pressure dynamics), the pressure built up while the valve
was closed leaves a blob when it opens (a flow pulse decaying with its own time constant), and
speed-synchronised flow follows the *commanded* TCP speed (what a controller knows) or the
measured one. ``GLUE_PRESETS["realistic"]`` holds values from dispensing practice, each with its
source. The flow's volume over a step is integrated exactly (the lag's response to a set-point
held over the step, the blob's exponential, the valve's switching instant inside the step), so a
delay moves the bead by ``v * delay`` to well under a droplet. Pump saturation (speed-synchronised
flow at ``max_flow_factor``) is accounted for: the TCP path length and glue volume it cost are in
:class:`Deposit`.

Frames and units: world frame, mm, s. Landing points are also kept in the frame of the body they
landed on, taken at the moment of landing, so a sole moving on the belt gets its bead in its own
(sole) frame.
"""

from __future__ import annotations

import functools
import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from .checks import check_array, check_choice, check_number
from .errors import InputError, LimitError, SimulationError

if TYPE_CHECKING:  # pybullet loads with the first World, not with this module
    from .world import World

__all__ = ["FLOW_MODES", "SPEED_SIGNALS", "GLUE_PRESETS", "GlueConfig", "Deposit", "Dispenser",
           "DispenserTiming", "check_particle_budget", "expected_droplets"]

logger = logging.getLogger(__name__)

FLOW_MODES = ("constant", "speed-synchronised")
"""``constant``: the flow of the paper's experiment; ``speed-synchronised``: flow proportional
to the TCP speed, as industrial dispensing controllers do."""

SPEED_SIGNALS = ("measured", "commanded")
"""What speed-synchronised flow follows: the TCP speed measured at each step, or the commanded
one (the trajectory the controller runs)."""

GLUE_PRESETS: dict[str, dict[str, Any]] = {
    "ideal": dict(valve_open_delay_ms=0.0, valve_close_delay_ms=0.0, flow_lag_ms=0.0,
                  blob_peak=0.0, blob_decay_ms=0.0, speed_signal="measured"),
    # Each value and where it comes from:
    # - valve_open_delay_ms 20, valve_close_delay_ms 30: a pneumatic dispensing valve answers
    #   its command in about 10-50 ms (the range issue 13 gives; the IVK adhesives guide,
    #   leitfaden.klebstoffe.com/?p=7526 "8.4.1 Typical application errors", lists "dosing too
    #   late, dosing too early" as the effect); ON and OFF responses differ, which is why glue
    #   controllers compensate them separately (Electro-Cam PS-6244 manual, section 5-4
    #   "Leading/Trailing Speed Comp"), and a gluing example switches its nozzle on 50 ms ahead
    #   of the point (CODESYS SoftMotion, Robotics_Trigger_Advanced). 20 / 30 ms are this
    #   project's choice inside that range, closing the slower (spring and exhaust).
    # - flow_lag_ms 30: the line between pump and valve is a resistance and a compliance (hose,
    #   trapped air), a first-order system (the RC form of the time-pressure dispensing models of
    #   Chen, Schoenau & Zhang, IEEE Trans. Electron. Packag. Manuf. 23(4), 2000); 30 ms is this
    #   project's assumption, inside the valve range above (a stiff, short line).
    # - blob_peak 0.5, blob_decay_ms 40: "initial blobs", caused by the pressure equalising along
    #   the line while the valve is closed, so that on opening the glue is under a higher
    #   pressure than while it flows (IVK guide, 8.4.1); +50 % of the flow decaying over 40 ms
    #   (extra volume 0.5 * 40 ms of flow = 3 mm^3 at 150 mm^3/s, about 2 mm of a default bead)
    #   is this project's assumption.
    # - speed_signal "commanded": a dispensing controller synchronises the flow with the
    #   programmed TCP speed it sends to the robot (issue 13), not a measured one.
    "realistic": dict(valve_open_delay_ms=20.0, valve_close_delay_ms=30.0, flow_lag_ms=30.0,
                      blob_peak=0.5, blob_decay_ms=40.0, speed_signal="commanded"),
}
"""Dispensing-physics presets: ``ideal`` (no delay, lag or blob: the glue the flow says, where
and when it says it) and ``realistic`` (values from dispensing practice, sources in the comment
above); apply one with :meth:`GlueConfig.with_preset`."""

_FLYING, _LANDED, _MISSED = 0, 1, 2
_RAY_THREADS = 1  # measured: one thread beats PyBullet's thread pool for batches of < ~1000 rays


@dataclass(frozen=True)
class GlueConfig:
    """Settings of the glue dispenser.

    Attributes:
        flow_mm3_s: volumetric flow in [mm^3/s]; in ``speed-synchronised`` mode the flow at
            ``nominal_speed_mm_s``.
        droplet_volume_mm3: glue volume of one droplet in [mm^3].
        exit_speed_mm_s: droplet speed relative to the nozzle at the orifice in [mm/s].
        flow_mode: one of :data:`FLOW_MODES`.
        nominal_speed_mm_s: TCP speed in [mm/s] at which the synchronised flow is ``flow_mm3_s``.
        max_flow_factor: the synchronised flow is capped at this multiple of ``flow_mm3_s`` (the
            pump's limit).
        cone_half_angle_deg: droplet directions are uniform (in solid angle) inside a cone of
            this half-angle about the nozzle axis, in [deg].
        orifice_diameter_mm: droplets leave from uniformly random points of the orifice disc.
        exit_offset_mm: contact is looked for only once a droplet is this far [mm] out of the
            orifice (after ``exit_offset_mm / exit_speed_mm_s`` of flight): rays starting on the
            nozzle's tip face, where the orifice is, were seen to hit the nozzle itself.
        ray_interval_steps: cast the rays every this many calls of :meth:`Dispenser.step`
            (emission stays exact): each ray then spans that many steps, the chord's error grows
            with the square (1.2e-3 mm at 1, 4.9e-3 mm at 2 steps of 1 ms) and moving bodies are
            seen that much more coarsely; 1 (the default) is one ray test per step.
        max_particles: the most droplets one dispenser may emit; more is a SimulationError.
        max_flight_s: a droplet still flying after this time in [s] is missed.
        floor_z_mm: a droplet below this world height in [mm] is missed.
        valve_open_delay_ms: the valve opens this long [ms] after it is told to.
        valve_close_delay_ms: and closes this long [ms] after it is told to (the glue flows on
            meanwhile, at the nozzle's last pose once the motion is over).
        flow_lag_ms: time constant [ms] of the first-order lag between the flow's set-point and
            the flow (0: none). It acts on every change of the set-point: a speed change under
            speed-synchronised flow, the cap.
        blob_peak: extra flow when the valve opens, a multiple of ``flow_mm3_s``, decaying
            exponentially with ``blob_decay_ms`` (extra volume ``blob_peak * flow_mm3_s *
            blob_decay_ms``); 0 for none.
        blob_decay_ms: the blob's time constant [ms] (> 0 when ``blob_peak`` > 0).
        speed_signal: what speed-synchronised flow follows, one of :data:`SPEED_SIGNALS`
            (``commanded`` needs the command given to :class:`Dispenser`).
    """

    flow_mm3_s: float = 150.0
    droplet_volume_mm3: float = 0.1
    exit_speed_mm_s: float = 1000.0
    flow_mode: str = "constant"
    nominal_speed_mm_s: float = 100.0
    max_flow_factor: float = 3.0
    cone_half_angle_deg: float = 2.0
    orifice_diameter_mm: float = 0.8
    exit_offset_mm: float = 0.2
    ray_interval_steps: int = 1
    max_particles: int = 200_000
    max_flight_s: float = 0.5
    floor_z_mm: float = -100.0
    valve_open_delay_ms: float = 0.0
    valve_close_delay_ms: float = 0.0
    flow_lag_ms: float = 0.0
    blob_peak: float = 0.0
    blob_decay_ms: float = 0.0
    speed_signal: str = "measured"

    def with_preset(self, name: str) -> GlueConfig:
        """These settings with the dispensing physics of ``GLUE_PRESETS[name]``."""
        from dataclasses import replace

        return replace(self, **GLUE_PRESETS[check_choice(name, "glue preset", GLUE_PRESETS)])

    @property
    def preset(self) -> str | None:
        """The name of the preset whose physics these settings have, or None (custom)."""
        for name, values in GLUE_PRESETS.items():
            if all(getattr(self, k) == v for k, v in values.items()):
                return name
        return None

    @property
    def ideal(self) -> bool:
        """No valve delay, lag or blob, and the measured speed (today's dispenser)."""
        return self.preset == "ideal"

    def __post_init__(self):
        for name, value in vars(self).items():  # True is an int: 1 mm^3/s would pass
            if isinstance(value, bool):
                raise LimitError(f"GlueConfig.{name} must be a number, got {value!r}", name=name,
                                 value=None)
        for name in ("flow_mm3_s", "droplet_volume_mm3", "exit_speed_mm_s", "nominal_speed_mm_s",
                     "max_flight_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise LimitError(f"GlueConfig.{name} must be a finite number > 0, got {value!r}",
                                 name=name, value=value)
        for name in ("cone_half_angle_deg", "orifice_diameter_mm", "exit_offset_mm"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise LimitError(f"GlueConfig.{name} must be a finite number >= 0, got {value!r}",
                                 name=name, value=value)
        if self.flow_mode not in FLOW_MODES:
            raise InputError(f"GlueConfig.flow_mode must be one of {FLOW_MODES}, "
                             f"got {self.flow_mode!r}")
        if not (math.isfinite(self.max_flow_factor) and self.max_flow_factor >= 1):
            raise LimitError(f"GlueConfig.max_flow_factor must be >= 1, got {self.max_flow_factor}",
                             name="max_flow_factor", value=self.max_flow_factor)
        if not self.cone_half_angle_deg < 90:
            raise LimitError("GlueConfig.cone_half_angle_deg must be < 90, got "
                             f"{self.cone_half_angle_deg}", name="cone_half_angle_deg",
                             value=self.cone_half_angle_deg)
        for name in ("max_particles", "ray_interval_steps"):
            value = getattr(self, name)
            if not (isinstance(value, (int, np.integer)) and value > 0):
                raise LimitError(f"GlueConfig.{name} must be an int > 0, got {value!r}",
                                 name=name, value=value)
        if not math.isfinite(self.floor_z_mm):
            raise LimitError(f"GlueConfig.floor_z_mm must be finite, got {self.floor_z_mm}",
                             name="floor_z_mm", value=self.floor_z_mm)
        for name in ("valve_open_delay_ms", "valve_close_delay_ms", "flow_lag_ms", "blob_decay_ms"):
            check_number(getattr(self, name), name, low=0.0, high=1000.0)
        check_number(self.blob_peak, "blob_peak", low=0.0, high=100.0)
        if self.blob_peak > 0 and not self.blob_decay_ms > 0:
            raise LimitError("GlueConfig.blob_decay_ms must be > 0 when blob_peak is > 0, got "
                             f"{self.blob_decay_ms}", name="blob_decay_ms", value=self.blob_decay_ms)
        check_choice(self.speed_signal, "speed_signal", SPEED_SIGNALS)


def expected_droplets(config: GlueConfig, duration_s: float, *,
                      path_length_mm: float | None = None) -> int:
    """The most droplets a dispensing run can emit (an upper bound, rounded up).

    Args:
        config: the glue settings.
        duration_s: how long the dispenser is on, in [s].
        path_length_mm: length in [mm] the TCP travels while on; used by the speed-synchronised
            mode, whose volume is ``flow / nominal_speed * length``. Without it, that mode is
            bounded by its capped flow ``flow * max_flow_factor`` over the whole duration.
    """
    if not (math.isfinite(duration_s) and duration_s >= 0):
        raise LimitError(f"duration_s must be finite and >= 0, got {duration_s}",
                         name="duration_s", value=duration_s)
    if config.flow_mode == "constant":
        volume = config.flow_mm3_s * duration_s
    elif path_length_mm is None:
        volume = config.flow_mm3_s * config.max_flow_factor * duration_s
    else:
        if not (math.isfinite(path_length_mm) and path_length_mm >= 0):
            raise LimitError(f"path_length_mm must be finite and >= 0, got {path_length_mm}",
                             name="path_length_mm", value=path_length_mm)
        volume = min(config.flow_mm3_s / config.nominal_speed_mm_s * path_length_mm,
                     config.flow_mm3_s * config.max_flow_factor * duration_s)
    # the physics adds at most: the flow on during the close delay, the lag's memory (a
    # first-order lag of a bounded set-point delivers at most its bound times tau more) and one
    # blob per opening (one here)
    q_max = config.flow_mm3_s * (1.0 if config.flow_mode == "constant" else config.max_flow_factor)
    volume += (q_max * (config.valve_close_delay_ms + config.flow_lag_ms) / 1e3
               + config.blob_peak * config.flow_mm3_s * config.blob_decay_ms / 1e3)
    return math.ceil(volume / config.droplet_volume_mm3 - 1e-9)


def check_particle_budget(config: GlueConfig, duration_s: float, *,
                          path_length_mm: float | None = None) -> int:
    """Refuse, before anything runs, a flow that would create more than ``max_particles``.

    Args: as :func:`expected_droplets`.

    Returns:
        The bound on the number of droplets (see :func:`expected_droplets`).

    Raises:
        SimulationError: the bound exceeds ``config.max_particles``.
    """
    n = expected_droplets(config, duration_s, path_length_mm=path_length_mm)
    if n > config.max_particles:
        raise SimulationError(
            f"glue flow of {config.flow_mm3_s:g} mm^3/s ({config.flow_mode}) for {duration_s:g} s "
            f"at {config.droplet_volume_mm3:g} mm^3 per droplet would create {n} droplets, more "
            f"than max_particles={config.max_particles}; raise droplet_volume_mm3 or "
            f"max_particles")
    return n


@dataclass(frozen=True)
class Deposit:
    """Where the glue went: the droplets of one dispensing run once all have settled.

    Attributes:
        points_mm: (K, 3) landing points of the droplets that landed on a target body, in mm,
            world frame at the moment of landing.
        points_body_mm: (K, 3) the same points in the base frame of the body each landed on
            (for a sole added with sole-frame vertices: the sole frame), in mm.
        volumes_mm3: (K,) glue volume of each landed droplet in [mm^3].
        emit_times_s: (K,) when each landed droplet left the nozzle, in [s].
        land_times_s: (K,) when it landed, in [s].
        hit_body: (K,) PyBullet id of the target body each droplet landed on.
        missed_points_mm: (J, 3) where each missed droplet ended (its hit point on another body,
            or its last position), mm, world frame.
        missed_body: (J,) the body each missed droplet hit; -1 for none (it fell below the floor
            or flew too long).
        emitted_count: number of droplets emitted (K + J).
        droplet_volume_mm3: volume of one droplet in [mm^3].
        underdosed_length_mm: TCP path length [mm] over which speed-synchronised flow was held at
            its cap (``max_flow_factor``): the pump could not follow the speed.
        missing_volume_mm3: the glue the cap withheld there [mm^3] (what the synchronised flow
            asked for minus what the pump gave).
        blob_volume_mm3: the extra glue of the opening blobs [mm^3] (0 without one).
    """

    points_mm: np.ndarray
    points_body_mm: np.ndarray
    volumes_mm3: np.ndarray
    emit_times_s: np.ndarray
    land_times_s: np.ndarray
    hit_body: np.ndarray
    missed_points_mm: np.ndarray
    missed_body: np.ndarray
    emitted_count: int
    droplet_volume_mm3: float
    underdosed_length_mm: float = 0.0
    missing_volume_mm3: float = 0.0
    blob_volume_mm3: float = 0.0

    @property
    def landed_count(self) -> int:
        """Number of droplets on a target body."""
        return len(self.points_mm)

    @property
    def missed_count(self) -> int:
        """Number of droplets that did not land on a target body."""
        return len(self.missed_body)

    @property
    def emitted_volume_mm3(self) -> float:
        """Glue volume emitted in [mm^3]."""
        return self.emitted_count * self.droplet_volume_mm3

    @property
    def missed_fraction(self) -> float:
        """Share of the emitted glue volume that did not land on a target body, in [0, 1]."""
        return self.missed_count / self.emitted_count

    def missed_on(self, body: int) -> int:
        """Number of missed droplets that hit ``body`` (-1: those that hit nothing)."""
        return int(np.count_nonzero(self.missed_body == body))


# -- the per-step kernels, compiled with numba on first use --------------------------------------
# Per step only a few droplets are emitted and a few dozen fly; numpy spends ~1 us per call on
# arrays that small, and a step takes ~20 of them. Each loop below is one numba call (~1 us).
# Measured on the whole command, compile and cache load included (default cycle, 6608 steps,
# CPU s of the execute stage): numba 0.87-0.89 with its cache (numba's import and the cache load
# ~0.45 of it), 1.81 on a fresh clone (compiling); numpy drop-ins of the same loops, bit-identical
# deposit, 1.34-1.48. So numba stays here, and only here (benchmarks/bench_startup.py shows the
# fresh-clone cost); numba itself is imported on the first Dispenser, not before.

def _emit_kernel(pos, vel, t_emit, t_pos, start, n_new, t_s, dt, age0, before, rate, p, v, d,
                 exit_speed, dir_local, off_local, j, clear_s, g):
    """Write droplets start .. start+n_new-1 as they leave the nozzle (see Dispenser._emit),
    each already flown ``clear_s`` clear of the orifice (that stretch is not ray-tested). The
    glue flowed over ``[t_s - age0 - dt, t_s - age0]`` (age0 = 0: the whole step)."""
    dx, dy, dz = d[0], d[1], d[2]
    if abs(dx) < 0.9:
        ex, ey, ez = 0.0, dz, -dy  # d x (1, 0, 0)
    else:
        ex, ey, ez = -dz, 0.0, dx  # d x (0, 1, 0)
    k = 1.0 / math.sqrt(ex * ex + ey * ey + ez * ez)
    e1 = (ex * k, ey * k, ez * k)
    e2 = (dy * e1[2] - dz * e1[1], dz * e1[0] - dx * e1[2], dx * e1[1] - dy * e1[0])
    for i in range(n_new):
        # droplet i leaves when the flowed volume reaches i + 1 droplets (before: the fraction
        # of a droplet flowed until the step began, rate: droplets/s): its age at t_s
        age = age0 + min(max(dt - ((i + 1) - before) / rate, 0.0), dt)
        r = start + i
        a0, a1, a2 = dir_local[j + i, 0], dir_local[j + i, 1], dir_local[j + i, 2]
        o0, o1 = off_local[j + i, 0], off_local[j + i, 1]
        for c in range(3):
            v0 = exit_speed * (a0 * e1[c] + a1 * e2[c] + a2 * d[c]) + v[c]
            x0 = p[c] - age * v[c] + o0 * e1[c] + o1 * e2[c]  # the orifice then
            pos[r, c] = x0 + clear_s * v0 + 0.5 * clear_s * clear_s * g[c]
            vel[r, c] = v0 + clear_s * g[c]
        t_emit[r] = t_s - age
        t_pos[r] = t_s - age + clear_s


def _advance_kernel(pos, vel, t_pos, state, lo, n, t_s, g, ray_from, ray_to, ray_h, rows):
    """Fly every droplet of lo..n-1 still flying to t_s (exact ballistic flight); returns the
    number m of rays written to ray_from/ray_to (old, new position), and the new lo."""
    while lo < n and state[lo] != _FLYING:
        lo += 1
    m = 0
    for i in range(lo, n):
        if state[i] != _FLYING:
            continue
        h = t_s - t_pos[i]
        if h <= 0.0:  # not yet clear of the orifice
            continue
        for c in range(3):
            ray_from[m, c] = pos[i, c]
            x = pos[i, c] + h * vel[i, c] + 0.5 * h * h * g[c]
            ray_to[m, c] = x
            pos[i, c] = x
            vel[i, c] += h * g[c]
        t_pos[i] = t_s
        ray_h[m] = h
        rows[m] = i
        m += 1
    return m, lo


def _settle_kernel(m, rows, hit_body, hit_frac, ray_from, ray_to, ray_h, targets, t_s, floor_z,
                   max_flight, pos, t_emit, t_land, state, body, landed_rows):
    """Land or miss the droplets whose rays hit something, fell or flew too long; returns the
    number landed on a target (their rows in landed_rows) and the number settled."""
    n_landed = 0
    n_settled = 0
    for j in range(m):
        i = rows[j]
        b = hit_body[j]
        if b >= 0:
            for c in range(3):  # the hit point on the ray
                pos[i, c] = ray_from[j, c] + hit_frac[j] * (ray_to[j, c] - ray_from[j, c])
            t_land[i] = t_s - ray_h[j] * (1.0 - hit_frac[j])
            body[i] = b
            state[i] = _MISSED
            for tb in targets:
                if tb == b:
                    state[i] = _LANDED
                    landed_rows[n_landed] = i
                    n_landed += 1
                    break
            n_settled += 1
        elif pos[i, 2] < floor_z or t_s - t_emit[i] > max_flight:
            state[i] = _MISSED
            t_land[i] = t_s
            n_settled += 1
    return n_landed, n_settled


def _body_frame_kernel(pos, local, body, rows, n, tb, origin, quat):
    """local[i] = R(quat)^T (pos[i] - origin) for the rows i of rows[:n] that landed on tb."""
    x, y, z, w = quat[0], quat[1], quat[2], quat[3]
    r = ((1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)),
         (2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)),
         (2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)))
    for j in range(n):
        i = rows[j]
        if body[i] != tb:
            continue
        p0, p1, p2 = pos[i, 0] - origin[0], pos[i, 1] - origin[1], pos[i, 2] - origin[2]
        for c in range(3):
            local[i, c] = r[0][c] * p0 + r[1][c] * p1 + r[2][c] * p2


@functools.cache
def _kernels():
    import numba

    jit = numba.njit(cache=True, nogil=True)
    return (jit(_emit_kernel), jit(_advance_kernel), jit(_settle_kernel),
            jit(_body_frame_kernel))


@dataclass
class DispenserTiming:
    """Wall time spent in each part of :meth:`Dispenser.step`, in [s], and the work done."""

    emit_s: float = 0.0
    integrate_s: float = 0.0
    ray_test_s: float = 0.0
    bookkeeping_s: float = 0.0
    steps: int = 0
    rays: int = 0

    @property
    def total_s(self) -> float:
        """All of it, in [s]."""
        return self.emit_s + self.integrate_s + self.ray_test_s + self.bookkeeping_s


class Dispenser:
    """A glue nozzle's droplets in a PyBullet world; call :meth:`step` after every physics step.

    Args:
        world: the world whose bodies the droplets can hit; its gravity and time step are used.
        config: glue settings.
        target_bodies: ids of the bodies glue should land on (the sole).
        rng: the source of the droplets' scatter.
        duration_s: if given, the particle budget is checked now (:func:`check_particle_budget`).
        path_length_mm: TCP path length for that check in speed-synchronised mode.
        command_speed: ``(t_s (K,), speed_mm_s (K,))``, the commanded TCP speed over time, which
            speed-synchronised flow follows when ``config.speed_signal`` is ``commanded``
            (interpolated at each step's end; held beyond its ends).

    Attributes:
        timing: where the wall time went (:class:`DispenserTiming`).

    Raises:
        InputError: no target body, or an id that is not a body of ``world``; a commanded
            speed signal without ``command_speed``, or a bad one.
        SimulationError: the particle budget is exceeded (when ``duration_s`` is given).
    """

    # one row per droplet ever emitted (set by _alloc, grown by doubling)
    _pos: np.ndarray
    _vel: np.ndarray
    _local: np.ndarray
    _t_pos: np.ndarray
    _t_emit: np.ndarray
    _t_land: np.ndarray
    _state: np.ndarray
    _body: np.ndarray

    def __init__(self, world: World, config: GlueConfig, *, target_bodies: Sequence[int],
                 rng: np.random.Generator, duration_s: float | None = None,
                 path_length_mm: float | None = None,
                 command_speed: tuple[np.ndarray, np.ndarray] | None = None):
        if not isinstance(config, GlueConfig):
            raise InputError(f"config must be a GlueConfig, got {type(config).__name__}")
        if not isinstance(rng, np.random.Generator):
            raise InputError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        targets = np.atleast_1d(np.asarray(target_bodies, dtype=np.int64))
        if targets.ndim != 1 or targets.size == 0:
            raise InputError("target_bodies must name at least one body")
        ids = set(world.bodies())
        for b in targets.tolist():
            if b not in ids:
                raise InputError(f"target body {b} is not a body of the world "
                                 f"(bodies: {sorted(ids)})")
        if duration_s is not None:
            check_particle_budget(config, duration_s, path_length_mm=path_length_mm)
        self._command = None
        if command_speed is not None:
            ct = check_array(command_speed[0], "command_speed times", (None,), min_rows=1)
            cv = check_array(command_speed[1], "command_speed speeds", (len(ct),))
            if np.any(np.diff(ct) <= 0) or np.any(cv < 0):
                raise InputError("command_speed: times must increase and speeds be >= 0")
            self._command = (ct, cv)
        elif config.speed_signal == "commanded" and config.flow_mode != "constant":
            raise InputError("speed_signal 'commanded' needs the commanded speed "
                             "(Dispenser(..., command_speed=(t_s, speed_mm_s)))")
        self.world = world
        self.config = config
        self.targets = targets
        self._rng = rng
        self._g = np.asarray(world.gravity_mm_s2, dtype=float)
        self._dt = world.timestep_s
        self._cos_cone = math.cos(math.radians(config.cone_half_angle_deg))
        self._clear_s = config.exit_offset_mm / config.exit_speed_mm_s
        self._t: float | None = None
        self._acc = 0.0  # glue flowed but not yet emitted, in droplets (< 1)
        self._n = 0  # droplets emitted so far
        self._lo = 0  # every droplet before this index has settled
        self._flying = 0
        self._calls = 0
        self._finished = False
        self._target_origin: np.ndarray | None = None  # the first target's origin at the last cast
        self._cast_t = 0.0
        self._dir_local = np.empty((0, 3))  # pre-drawn scatter, see _draw
        self._off_local = np.empty((0, 2))
        self._spare = 0
        # the dispensing physics (see GlueConfig): valve command and effective state, the
        # lagged flow, the last opening (for the blob), what the pump's cap withheld
        self._ideal = config.ideal
        self._cmd: bool | None = None
        self._valve_events: list[tuple[float, bool]] = []
        self._open = False
        self._t_opened = 0.0
        self._q_lag: float | None = None
        self._underdosed_mm = 0.0
        self._missing_mm3 = 0.0
        self._blob_mm3 = 0.0
        self._emit_k, self._advance_k, self._settle_k, self._frame_k = _kernels()
        self.timing = DispenserTiming()
        self._alloc(4096)

    # -- storage: one row per droplet ever emitted, grown by doubling ------------------------
    def _alloc(self, capacity: int) -> None:
        old = getattr(self, "_pos", None)
        new: dict[str, np.ndarray] = {"_pos": np.empty((capacity, 3)), "_vel": np.empty((capacity, 3)),
               "_local": np.zeros((capacity, 3)), "_t_pos": np.empty(capacity),
               "_t_emit": np.empty(capacity), "_t_land": np.zeros(capacity),
               "_state": np.full(capacity, _FLYING, dtype=np.int8),
               "_body": np.full(capacity, -1, dtype=np.int64)}
        if old is not None:
            for name, arr in new.items():
                arr[: self._n] = getattr(self, name)[: self._n]
        for name, arr in new.items():
            setattr(self, name, arr)
        # scratch for one step's rays
        self._ray_from = np.empty((capacity, 3))
        self._ray_to = np.empty((capacity, 3))
        self._ray_h = np.empty(capacity)
        self._rows = np.empty(capacity, dtype=np.int64)
        self._landed_rows = np.empty(capacity, dtype=np.int64)

    @property
    def emitted_count(self) -> int:
        """Droplets emitted so far."""
        return self._n

    @property
    def flying_count(self) -> int:
        """Droplets in flight now."""
        return self._flying

    def flow_mm3_s(self, tcp_speed_mm_s: float) -> float:
        """The flow's set-point in [mm^3/s] at a TCP speed in [mm/s], following the flow mode
        (capped at ``max_flow_factor`` times the nominal flow)."""
        c = self.config
        if c.flow_mode == "constant":
            return c.flow_mm3_s
        return c.flow_mm3_s * min(tcp_speed_mm_s / c.nominal_speed_mm_s, c.max_flow_factor)

    def commanded_speed_mm_s(self, t_s: float) -> float:
        """The commanded TCP speed [mm/s] at ``t_s`` (needs ``command_speed``)."""
        if self._command is None:
            raise InputError("no commanded speed was given to this Dispenser")
        return float(np.interp(t_s, *self._command))

    # -- the loop ---------------------------------------------------------------------------
    def step(self, t_s: float, nozzle_pos_mm, nozzle_dir, tcp_vel_mm_s, *, on: bool = True) -> None:
        """Advance the glue to time ``t_s``: emit the droplets of the flow since the last call,
        fly every droplet, land those whose path touched a body.

        Call it after each physics step. The first call covers one world time step.

        Args:
            t_s: simulation time now, in [s]; must increase from call to call.
            nozzle_pos_mm: (3,) the nozzle orifice (TCP) now, mm, world frame.
            nozzle_dir: (3,) unit vector along which glue leaves the nozzle, world frame.
            tcp_vel_mm_s: (3,) the TCP's velocity now in [mm/s], world frame; droplets inherit it,
                and the speed-synchronised flow follows its norm.
            on: whether the valve is open during this step (flying droplets fly either way).

        Raises:
            InputError: a vector of the wrong shape, not finite, or a direction that is not unit.
            SimulationError: time did not advance, the dispenser was finished, or the droplets
                would exceed ``max_particles``.
        """
        t0 = time.perf_counter()
        if self._finished:
            raise SimulationError("the dispenser was finished; make a new Dispenser")
        # contiguous: a column of a rotation matrix would otherwise make numba compile anew
        p = np.ascontiguousarray(nozzle_pos_mm, dtype=float)
        d = np.ascontiguousarray(nozzle_dir, dtype=float)
        v = np.ascontiguousarray(tcp_vel_mm_s, dtype=float)
        if p.shape != (3,) or d.shape != (3,) or v.shape != (3,):
            raise InputError(f"Expected nozzle_pos_mm, nozzle_dir, tcp_vel_mm_s of shape (3,), got "
                             f"{p.shape}, {d.shape}, {v.shape}")
        px, py, pz = p.tolist()
        dx, dy, dz = d.tolist()
        vx, vy, vz = v.tolist()
        norm2 = dx * dx + dy * dy + dz * dz
        if not (math.isfinite(px + py + pz + vx + vy + vz) and abs(norm2 - 1.0) < 1e-6):
            raise InputError(f"at t_s={t_s}: nozzle_dir must be a unit vector and positions and "
                             f"velocities finite, got dir {d} (|dir|^2={norm2:.9g}), pos {p}, "
                             f"vel {v}")
        dt = self._dt if self._t is None else t_s - self._t
        if not dt > 0:
            raise SimulationError(f"t_s={t_s} does not come after the previous step's "
                                  f"t_s={self._t}")
        self._t = float(t_s)
        speed = math.sqrt(vx * vx + vy * vy + vz * vz)
        if self._ideal:  # the flow at this speed over the whole step (as few calls as before)
            if on:
                c = self.config
                q = self.flow_mm3_s(speed)
                if c.flow_mode != "constant" and speed > c.nominal_speed_mm_s * c.max_flow_factor:
                    self._count_cap(speed, dt)
                if q > 0.0:
                    rate = q / c.droplet_volume_mm3
                    self._emit_volume(self._t, dt, 0.0, rate, rate * dt, p, d, v)
        else:
            self._emit_physics(self._t, dt, p, d, v, speed, bool(on))
        self.timing.emit_s += time.perf_counter() - t0
        self._calls += 1
        if self._calls % self.config.ray_interval_steps == 0:
            self._fly(self._t)

    def on_step(self, i: int, t_s: float, tcp_pos_mm, tcp_rot, tcp_vel_mm_s) -> None:
        """:meth:`step` as the execution loop's hook (``cell.execute.execute(on_step=...)``): glue
        leaves along the TCP frame's z axis (the nozzle axis); ``tcp_rot`` is (3, 3), ``i`` the
        step index (unused)."""
        self.step(t_s, tcp_pos_mm, np.asarray(tcp_rot, dtype=float)[:, 2], tcp_vel_mm_s)

    def _draw(self, n: int) -> None:
        """Have the scatter of the next ``n`` droplets drawn, in the nozzle frame (e1, e2, axis).

        Drawn in blocks: one generator call per 1024 droplets, not one per step.
        """
        if self._spare + n > len(self._dir_local):
            m = max(n, 1024)
            u = self._rng.random((m, 4))
            cos_a = 1.0 - u[:, 0] * (1.0 - self._cos_cone)  # uniform in solid angle
            sin_a = np.sqrt(np.maximum(1.0 - cos_a * cos_a, 0.0))
            phi = 2.0 * np.pi * u[:, 1]
            r = 0.5 * self.config.orifice_diameter_mm * np.sqrt(u[:, 2])  # uniform on the disc
            psi = 2.0 * np.pi * u[:, 3]
            self._dir_local = np.column_stack([np.cos(phi) * sin_a, np.sin(phi) * sin_a, cos_a])
            self._off_local = np.column_stack([r * np.cos(psi), r * np.sin(psi)])
            self._spare = 0

    def _count_cap(self, speed: float, dt: float) -> None:
        """Account for pump saturation over ``dt`` of dispensing at ``speed``."""
        c = self.config
        if c.flow_mode != "constant" and speed > c.nominal_speed_mm_s * c.max_flow_factor:
            self._underdosed_mm += speed * dt
            self._missing_mm3 += (c.flow_mm3_s * (speed / c.nominal_speed_mm_s - c.max_flow_factor)
                                  * dt)

    def _emit_physics(self, t_s: float, dt: float, p: np.ndarray, d: np.ndarray, v: np.ndarray,
                      speed: float, on: bool) -> None:
        """The dispenser with valve delays, flow lag and blob: the exact volume over the step's
        open part, spread evenly over it."""
        c = self.config
        t0 = t_s - dt
        if on != self._cmd:  # a command edge at the step's start: the valve follows later
            delay = c.valve_open_delay_ms if on else c.valve_close_delay_ms
            self._valve_events.append((t0 + delay / 1e3, on))
            self._cmd = on
        if c.speed_signal == "commanded" and c.flow_mode != "constant":
            speed = self.commanded_speed_mm_s(t_s)
        q_set = self.flow_mm3_s(speed)
        q0 = q_set if self._q_lag is None else self._q_lag
        tau = c.flow_lag_ms / 1e3
        decay = math.exp(-dt / tau) if tau > 0 else 0.0
        self._q_lag = q_set + (q0 - q_set) * decay
        # the open stretches of (t0, t_s]: the valve's effective state, switching at its events
        spans, a = [], t0
        while self._valve_events and self._valve_events[0][0] <= t_s + 1e-9:  # (float sums of dt)
            t_ev, state = self._valve_events.pop(0)
            t_ev = min(max(t_ev, t0), t_s)
            if self._open and t_ev > a:
                spans.append((a, t_ev))
            if state and not self._open:
                self._t_opened = t_ev
            self._open, a = state, t_ev
        if self._open and t_s > a:
            spans.append((a, t_s))
        if not spans:
            return
        volume = 0.0
        for a, b in spans:
            self._count_cap(speed, b - a)
            lag = q_set * (b - a)
            if tau > 0:
                lag += (q0 - q_set) * tau * (math.exp(-(a - t0) / tau) - math.exp(-(b - t0) / tau))
            volume += lag
            if c.blob_peak > 0:
                tb = c.blob_decay_ms / 1e3
                blob = (c.blob_peak * c.flow_mm3_s * tb * (math.exp(-(a - self._t_opened) / tb)
                                                           - math.exp(-(b - self._t_opened) / tb)))
                self._blob_mm3 += blob
                volume += blob
        start, end = spans[0][0], spans[-1][1]
        if volume <= 0.0 or end <= start:
            return
        n = volume / c.droplet_volume_mm3
        self._emit_volume(t_s, end - start, t_s - end, n / (end - start), n, p, d, v)

    def _emit_volume(self, t_s: float, dt: float, age0: float, rate: float, n: float,
                     p: np.ndarray, d: np.ndarray, v: np.ndarray) -> None:
        """Emit ``n`` droplets' worth of glue (plus the carried fraction), flowed at ``rate``
        droplets/s over ``[t_s - age0 - dt, t_s - age0]``."""
        c = self.config
        # counted in droplets; a droplet due within 1e-9 of one is due (float sums of q * dt)
        before = self._acc
        total = before + n
        n_new = math.floor(total + 1e-9)
        self._acc = max(total - n_new, 0.0)
        if n_new == 0:
            return
        s = self._n
        if s + n_new > c.max_particles:
            raise SimulationError(f"at t_s={t_s:.6g} the dispenser would exceed max_particles="
                                  f"{c.max_particles} droplets; raise droplet_volume_mm3 or "
                                  "max_particles")
        if s + n_new > len(self._pos):
            self._alloc(max(2 * len(self._pos), s + n_new))
        self._draw(n_new)
        self._emit_k(self._pos, self._vel, self._t_emit, self._t_pos, s, n_new, t_s, dt,
                     float(age0), before, float(rate), p, v, d, float(c.exit_speed_mm_s),
                     self._dir_local,
                     self._off_local, self._spare, self._clear_s, self._g)
        self._spare += n_new
        self._n += n_new
        self._flying += n_new

    def _fly(self, t_s: float) -> None:
        t0 = time.perf_counter()
        c = self.config
        m, self._lo = self._advance_k(self._pos, self._vel, self._t_pos, self._state, self._lo,
                                      self._n, t_s, self._g, self._ray_from, self._ray_to,
                                      self._ray_h, self._rows)
        if m == 0:
            self.timing.integrate_s += time.perf_counter() - t0
            return
        # Targets that moved since the last cast (soles on a running belt, moving together) are
        # hit along each droplet's path relative to them: a ray starts where its droplet was at
        # the last cast, carried along with the targets (droplets emitted since start at the
        # nozzle, clear of them). Cast in the world alone, a droplet a hair above a surface rising
        # under it was seen to fall through the sole (0.2 % of the glue at 100 mm/s).
        here = self.world.pose(int(self.targets[0]))[0]
        shift = None
        if self._target_origin is not None and np.any(here != self._target_origin):
            shift = here - self._target_origin
            old = self._ray_h[:m] >= t_s - self._cast_t - 1e-12
            self._ray_from[:m][old] += shift
        self._target_origin, self._cast_t = here, t_s
        t1 = time.perf_counter()
        hit_body, hit_frac = self.world.ray_first_hits(self._ray_from[:m], self._ray_to[:m],
                                                       threads=_RAY_THREADS)
        t2 = time.perf_counter()
        n_landed, n_settled = self._settle_k(
            m, self._rows, hit_body, hit_frac, self._ray_from, self._ray_to, self._ray_h, self.targets,
            t_s, float(c.floor_z_mm), float(c.max_flight_s), self._pos, self._t_emit,
            self._t_land, self._state, self._body, self._landed_rows)
        self._flying -= n_settled
        if n_landed:
            for tb in self.targets.tolist():
                origin, quat = self.world.pose(tb)  # the body's pose now, at landing
                self._frame_k(self._pos, self._local, self._body, self._landed_rows, n_landed, tb,
                              origin, quat)
        if shift is not None:  # hit points back to the world at the instant of the hit
            j = np.flatnonzero(old & (hit_body >= 0))
            self._pos[self._rows[j]] -= np.outer(1.0 - hit_frac[j], shift)
        t3 = time.perf_counter()
        tm = self.timing
        tm.integrate_s += t1 - t0
        tm.ray_test_s += t2 - t1
        tm.bookkeeping_s += t3 - t2
        tm.steps += 1
        tm.rays += m

    def close_valve(self, nozzle_pos_mm, nozzle_dir) -> float:
        """Tell the valve to close after the last :meth:`step` and dispense, at rest at the
        nozzle's last pose, until it has (``valve_close_delay_ms``; nothing without a delay).

        Returns:
            The simulated time [s] when the valve was closed.
        """
        if self._t is None or self._finished:
            raise SimulationError("close_valve needs a dispenser that has stepped and is not "
                                  "finished")
        if self._ideal or not (self._open or self._valve_events):
            return self._t
        still = np.zeros(3)
        self.step(self._t + self._dt, nozzle_pos_mm, nozzle_dir, still, on=False)
        while self._open or self._valve_events:
            self.step(self._t + self._dt, nozzle_pos_mm, nozzle_dir, still, on=False)
        return self._t

    def finish(self) -> Deposit:
        """Let the droplets still in flight settle (the valve closed), and return the deposit.

        Bodies are not moved meanwhile. Every droplet settles within ``max_flight_s``.

        Raises:
            SimulationError: no droplet was emitted, or the dispenser was finished already.
        """
        if self._finished:
            raise SimulationError("the dispenser was finished already")
        t = self._t if self._t is not None else 0.0
        if self._flying:
            self._fly(t)  # catch up with the last calls (ray_interval_steps > 1)
        while self.flying_count:
            t += self._dt
            self._fly(t)
        self._finished = True
        n = self._n
        if n == 0:
            raise SimulationError("the dispenser emitted no droplet (valve off, zero speed in "
                                  "speed-synchronised mode, or a run shorter than one droplet)")
        state = self._state[:n]
        landed = state == _LANDED
        missed = ~landed
        dep = Deposit(
            points_mm=self._pos[:n][landed].copy(),
            points_body_mm=self._local[:n][landed].copy(),
            volumes_mm3=np.full(int(landed.sum()), self.config.droplet_volume_mm3),
            emit_times_s=self._t_emit[:n][landed].copy(),
            land_times_s=self._t_land[:n][landed].copy(),
            hit_body=self._body[:n][landed].copy(),
            missed_points_mm=self._pos[:n][missed].copy(),
            missed_body=self._body[:n][missed].copy(),
            emitted_count=n,
            droplet_volume_mm3=self.config.droplet_volume_mm3,
            underdosed_length_mm=float(self._underdosed_mm),
            missing_volume_mm3=float(self._missing_mm3),
            blob_volume_mm3=float(self._blob_mm3),
        )
        logger.info("glue: %d droplets emitted, %d landed, %d missed (%.2f %%)", n,
                    dep.landed_count, dep.missed_count, 100 * dep.missed_fraction)
        return dep
