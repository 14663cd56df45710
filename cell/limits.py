"""The documented limits on work, and the estimates checked against them before the work starts.

A command that would plan, sample, scan or simulate more than these refuses at once, with its
estimate and the setting that caused it (exit status 2), instead of running until the memory is
gone. README, "Errors and guarantees", lists them. Only numpy is imported here.
"""

from __future__ import annotations

import math

from .errors import LimitError

__all__ = ["PLAN_BYTES_PER_KNOT", "MAX_PLAN_BYTES", "MAX_COORD_MM", "MAX_DURATION_S", "MAX_SAMPLES",
           "MAX_SCAN_RAYS",
           "MAX_CYCLE_S", "rest_to_rest_s", "check_plan_size", "check_samples", "check_cycle",
           "check_scan", "check_run"]

PLAN_BYTES_PER_KNOT = {"uniform-scale": 1_200, "time-optimal": 10_000, "constant-speed": 10_000}
"""Memory :func:`cell.planner.plan` holds per knot, by timing law (peak RSS of ``solecell plan``
for 100 000 knots: 0.12 GB uniform-scale, 1.0 GB for the phase-plane laws)."""

MAX_PLAN_BYTES = 500e6
"""The most memory a plan may need by that estimate: 50 000 knots with the phase-plane laws
(0.01 mm apart on a sole's rim), 416 000 with uniform-scale."""

MAX_COORD_MM = 1e6
"""The largest knot coordinate in [mm] (1 km: anything larger is in other units)."""

MAX_DURATION_S = 86_400.0
"""The longest trajectory :func:`cell.planner.plan` returns, in [s] (a day)."""

MAX_SAMPLES = 10_000_000
"""The most samples a trajectory is sampled at: 10 float64 columns are 0.8 GB in memory and about
1.5 GB of CSV (10 000 s at 1 kHz)."""

MAX_SCAN_RAYS = 20_000_000
"""The most laser rays one scan casts (profiles x rays per profile): each reserves 53 bytes of
cloud (1.1 GB at the limit) and writes up to 24 bytes of PLY; ten default scans (1.9 M rays)."""

MAX_CYCLE_S = 600.0
"""The longest cycle the arm executes, in [s]: 600 000 physics steps of 1 ms, about 5 minutes of
simulation with the glue."""

_SAMPLE_BYTES = 80  # t, pos, vel, acc: 10 float64 per sample
_RAY_BYTES = 53     # scanner.scan_body: two (N, 3) float64 clouds, an int32 and a bool per ray


def _size(n_bytes: float) -> str:
    for unit, scale in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.3g} {unit}"
    return f"{n_bytes / 1e3:.3g} kB"


def rest_to_rest_s(length_mm: float, v_max: float, a_max: float) -> float:
    """The least time in [s] to travel ``length_mm`` from rest to rest along a straight line at
    most ``v_max`` [mm/s] and ``a_max`` [mm/s^2]: a lower bound for any path of that length."""
    if length_mm <= v_max * v_max / a_max:
        return 2.0 * math.sqrt(length_mm / a_max)
    return length_mm / v_max + v_max / a_max


def check_plan_size(n_knots: int, timing: str) -> None:
    """Refuse a plan of ``n_knots`` whose memory estimate exceeds :data:`MAX_PLAN_BYTES`.

    Raises:
        KnotError: with the estimate and the most knots that law takes.
    """
    from .errors import KnotError

    per = PLAN_BYTES_PER_KNOT[timing]
    if n_knots * per > MAX_PLAN_BYTES:
        raise KnotError(f"{n_knots} knots: planning them ({timing}) would hold "
                        f"~{_size(n_knots * per)} ({per / 1e3:g} kB per knot); at most "
                        f"{_size(MAX_PLAN_BYTES)} (cell.limits.MAX_PLAN_BYTES): take at most "
                        f"{int(MAX_PLAN_BYTES // per)} knots")


def check_samples(duration_s: float, rate_hz: float, name: str = "rate_hz") -> int:
    """The number of samples of ``duration_s`` at ``rate_hz``, refused above :data:`MAX_SAMPLES`.

    Raises:
        LimitError: with ``name`` (the setting to change) and the estimate.
    """
    n = duration_s * rate_hz + 2
    if not n <= MAX_SAMPLES:
        raise LimitError(f"a {duration_s:.4g} s trajectory at {rate_hz:g} Hz is {n:.3g} samples "
                         f"(~{_size(n * _SAMPLE_BYTES)}); at most {MAX_SAMPLES:.0e} "
                         "(cell.limits.MAX_SAMPLES): lower the rate or shorten the motion",
                         name, rate_hz)
    return int(n)


def check_cycle(duration_s: float, name: str = "speed_mm_s", value: float | None = None) -> None:
    """Refuse a motion the arm would execute for more than :data:`MAX_CYCLE_S`.

    Raises:
        LimitError: with ``name`` and ``value`` (the setting that made it so long).
    """
    if not duration_s <= MAX_CYCLE_S:
        raise LimitError(f"the motion takes {duration_s:.4g} s: {duration_s * 1e3:.3g} physics "
                         f"steps of 1 ms to execute; at most {MAX_CYCLE_S:g} s "
                         "(cell.limits.MAX_CYCLE_S): faster limits or a shorter path", name, value)


def check_scan(scanner, conveyor, travel_mm: float) -> int:
    """The laser rays a scan over ``travel_mm`` of belt casts, refused above :data:`MAX_SCAN_RAYS`.

    Args:
        scanner: a :class:`~cell.scanner.ScannerConfig`.
        conveyor: a :class:`~cell.conveyor.ConveyorConfig` (its speed sets the profile spacing).
        travel_mm: belt travel scanned: the sole's length plus both margins, mm.

    Raises:
        LimitError: naming the setting furthest from its default (``scanner.spacing_mm``,
            ``scanner.rate_hz`` or ``conveyor.speed_mm_s``) and the estimate.
    """
    profiles = travel_mm * scanner.rate_hz / conveyor.speed_mm_s + 1
    rays = profiles * scanner.n_rays
    if rays <= MAX_SCAN_RAYS:
        return int(rays)
    from .conveyor import ConveyorConfig
    from .scanner import ScannerConfig

    s0, c0 = ScannerConfig(), ConveyorConfig()
    excess = {"scanner.spacing_mm": s0.spacing_mm / scanner.spacing_mm,
              "scanner.rate_hz": scanner.rate_hz / s0.rate_hz,
              "conveyor.speed_mm_s": c0.speed_mm_s / conveyor.speed_mm_s}
    name = max(excess, key=lambda k: excess[k])
    value = {"scanner.spacing_mm": scanner.spacing_mm, "scanner.rate_hz": scanner.rate_hz,
             "conveyor.speed_mm_s": conveyor.speed_mm_s}[name]
    raise LimitError(f"the scan would cast {rays:.3g} laser rays ({profiles:.3g} profiles of "
                     f"{scanner.n_rays} rays: {travel_mm:.0f} mm of belt at "
                     f"{conveyor.speed_mm_s:g} mm/s, {scanner.rate_hz:g} Hz, "
                     f"{scanner.spacing_mm:g} mm spacing; ~{_size(rays * _RAY_BYTES)} of points); "
                     f"at most {MAX_SCAN_RAYS:.0e} (cell.limits.MAX_SCAN_RAYS)", name, value)


def _footprint_mm(settings) -> tuple[float, float]:
    """(length, width) of the part's footprint in [mm], at most what the cycle will meet."""
    if settings.mesh:
        from .sole import mesh_extent_mm

        ext = mesh_extent_mm(settings.mesh)
        return float(max(ext[:2])), float(min(ext[:2]))
    from .sole import sole_length_mm

    if settings.random_sole:  # SoleSpec.random: sizes 36..47, width scale 0.93..1.07
        return sole_length_mm(36), 0.36 * sole_length_mm(36) * 0.93
    length = settings.sole.length_mm
    return length, 0.36 * length * settings.sole.width_scale


def check_run(settings) -> None:
    """Estimate a cell cycle's work from its settings and refuse it above the limits, before any
    stage runs: the scan's rays, the knots the glue path can give, the cycle's duration and
    samples, the glue's droplets.

    The estimates are lower bounds (the glue path is taken as 90 % of the perimeter of the ellipse
    inside the footprint's box, run at the cruise speed), so a cycle is refused only when it would
    certainly be too large; the stages check their exact figures again.

    Raises:
        LimitError: naming the setting (dotted path in :class:`~cell.cellrun.RunSettings`).
    """
    import dataclasses

    from .dispenser import check_particle_budget
    from .errors import SimulationError

    s = settings
    length, width = _footprint_mm(s)
    check_scan(s.scanner, s.conveyor, length + 2 * s.scanner.margin_mm)
    # the glue path is resampled every RimSettings.spacing_mm (0.5 mm); a sole's nearly convex
    # outline is shorter than its box's perimeter (1309 points of 1468 for the default sole), and
    # 1.5x that leaves room for a wavy one: more knots than this can never be taken
    big_l, big_w = length, width
    if s.random_sole:  # the largest SoleSpec.random can draw
        from .sole import sole_length_mm

        big_l, big_w = sole_length_mm(47), 0.36 * sole_length_mm(47) * 1.07
    most = int(1.5 * 2 * (big_l + big_w) / 0.5)
    if s.n_knots > most:
        raise LimitError(f"{s.n_knots} knots asked for, but a {big_l:.0f} x {big_w:.0f} mm "
                         f"part's glue path holds at most ~{most} points (one every 0.5 mm)",
                         "n_knots", s.n_knots)
    a, b = length / 2, width / 2  # Ramanujan's ellipse perimeter
    path = 0.9 * math.pi * (3 * (a + b) - math.sqrt((3 * a + b) * (a + 3 * b)))
    cruise, name = ((s.speed_mm_s, "speed_mm_s") if s.timing == "constant-speed"
                    else (s.v_max_mm_s, "v_max_mm_s"))
    duration = max(path / cruise, rest_to_rest_s(path, cruise, s.a_max_mm_s2))
    if duration > MAX_CYCLE_S:
        if path / cruise < 0.5 * duration:
            name = "a_max_mm_s2"
        raise LimitError(f"the cycle would take at least {duration:.0f} s ({path:.0f} mm of glue "
                         f"path at {cruise:g} mm/s, {s.a_max_mm_s2:g} mm/s^2); at most "
                         f"{MAX_CYCLE_S:g} s (cell.limits.MAX_CYCLE_S)", name,
                         getattr(s, name))
    check_samples(duration, s.rate_hz)
    glue = dataclasses.replace(s.glue, nominal_speed_mm_s=s.speed_mm_s)
    try:
        check_particle_budget(glue, duration, path_length_mm=path)
    except SimulationError as exc:
        raise LimitError(str(exc), "glue.flow_mm3_s", glue.flow_mm3_s) from None
