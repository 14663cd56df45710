"""The conveyor: the belt in PyBullet, its encoder, and the soles it carries.

The belt (``urdf/conveyor.urdf``) is a fixed body whose top surface is the world plane z = 0;
the world frame's origin lies on the scanner's laser plane, centred across the belt, +x the
travel direction (ARCHITECTURE.md). The belt's motion is kinematic: an encoder reading
``encoder_mm`` (belt travel since the start) moves every carried sole body with it. A sole sits
at a fixed :class:`SolePose` in the *belt frame*, which equals the world frame at encoder 0:

    world = R(yaw) @ p_sole + (x_mm + encoder_mm, y_mm, 0)

The belt's motion over time is :meth:`ConveyorConfig.travel_mm`: the nominal speed, stops
(decelerate at ``accel_mm_s2``, stand, accelerate again) and, on request, speed jitter. A scan
stitches with the encoder, so it copes with stops (profiles taken while the belt stands pile up
on one line instead of smearing the cloud).
"""

from __future__ import annotations

import dataclasses
import logging
import math
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .checks import check_number
from .errors import InputError, MeshError
from .resources import urdf_path
from .sole import Sole

if TYPE_CHECKING:  # pybullet loads with the first World, not with this module
    from .world import World

__all__ = ["URDF_PATH", "ConveyorConfig", "SolePose", "Conveyor"]

logger = logging.getLogger(__name__)

URDF_PATH = urdf_path("conveyor.urdf")
"""The project's conveyor model (belt 2000 x 400 mm, from world x = -700 to 1300 mm)."""


@dataclass(frozen=True)
class ConveyorConfig:
    """Settings of the conveyor.

    Attributes:
        speed_mm_s: nominal belt speed in [mm/s].
        belt_width_mm: belt width in [mm]; must match the URDF's belt.
        belt_length_mm: belt length in [mm]; must match the URDF's belt.
        jitter_frac: relative standard deviation of the belt speed when jitter is switched on
            (by the scanner's ``belt_jitter``), 0..0.5.
        jitter_tau_s: correlation time of that speed jitter in [s].
        urdf: another conveyor URDF (its base link's collision box is the belt), None = ours.
        accel_mm_s2: the belt's deceleration and acceleration at a stop in [mm/s^2].
        stops: ``((start_s, dwell_s), ...)`` in ascending order: at ``start_s`` the belt starts
            to decelerate, stands still for ``dwell_s`` and accelerates back to its speed; a
            stop must end before the next one starts (times in [s] since the profile's t = 0).
    """

    speed_mm_s: float = 100.0
    belt_width_mm: float = 400.0
    belt_length_mm: float = 2000.0
    jitter_frac: float = 0.05
    jitter_tau_s: float = 0.1
    urdf: str | None = None
    accel_mm_s2: float = 1000.0
    stops: tuple[tuple[float, float], ...] = ()

    def __post_init__(self):
        check_number(self.speed_mm_s, "speed_mm_s", positive=True)
        check_number(self.accel_mm_s2, "accel_mm_s2", positive=True)
        if not isinstance(self.stops, (list, tuple)) or not all(
                isinstance(st, (list, tuple)) for st in self.stops):
            raise InputError(f"stops must be a list of (start_s, dwell_s) pairs, got "
                             f"{self.stops!r}")
        stops = tuple(tuple(float(check_number(v, "stops")) for v in st) for st in self.stops)
        end = -math.inf
        for i, st in enumerate(stops):
            if len(st) != 2 or st[1] < 0:
                raise InputError(f"stops[{i}] must be (start_s, dwell_s >= 0), got {st}")
            if st[0] < end - 1e-9:  # a stop may start as the last one's ramp ends
                raise InputError(f"stops[{i}] starts at {st[0]:g} s, before the previous stop "
                                 f"ends ({end:g} s)")
            end = st[0] + st[1] + 2 * self.ramp_s
        object.__setattr__(self, "stops", stops)
        check_number(self.belt_width_mm, "belt_width_mm", positive=True)
        check_number(self.belt_length_mm, "belt_length_mm", positive=True)
        check_number(self.jitter_frac, "jitter_frac", low=0.0, high=0.5)
        check_number(self.jitter_tau_s, "jitter_tau_s", positive=True)
        if self.urdf is not None:  # a path, found before any stage runs
            if not isinstance(self.urdf, str) or not self.urdf:
                raise InputError(f"conveyor.urdf must be a file path or none, got {self.urdf!r}")
            from .io import check_readable

            check_readable(self.urdf, "URDF file")

    @property
    def ramp_s(self) -> float:
        """Duration of the deceleration (and of the acceleration) at a stop in [s]."""
        return self.speed_mm_s / self.accel_mm_s2

    @property
    def stop_loss_mm(self) -> float:
        """Travel a stop of zero dwell costs against running on, in [mm] (``v^2 / a``)."""
        return self.speed_mm_s * self.ramp_s

    def running_s(self, t_s) -> np.ndarray:
        """Seconds of nominal-speed running up to each of ``t_s`` (K,): travel / speed without
        jitter. Each stop takes ``dwell_s + ramp_s`` off (half a ramp at each end)."""
        t = np.asarray(t_s, dtype=float)
        out = t.copy()
        r = self.ramp_s
        for start, dwell in self.stops:
            tau = np.clip(t - start, 0.0, None)
            sig = np.clip(tau - r - dwell, 0.0, r)  # into the acceleration
            out -= np.where(tau < r, tau * tau / (2 * r), r / 2 + np.minimum(tau - r, dwell)
                            + sig - sig * sig / (2 * r))
        return out

    def time_at(self, travel_mm: float) -> float:
        """The first time in [s] (>= 0) at which the belt has travelled ``travel_mm`` [mm]
        (nominal speed and stops, no jitter; travel <= 0 is reached at t = 0)."""
        target = check_number(travel_mm, "travel_mm") / self.speed_mm_s  # in running seconds
        if target <= 0:
            return 0.0
        lo, hi = 0.0, target + sum(d + 2 * self.ramp_s for _, d in self.stops) + 1.0
        for _ in range(60):  # running_s is continuous and non-decreasing: bisection
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if float(self.running_s(mid)) < target else (lo, mid)
        return hi

    def shifted(self, t0_s: float) -> ConveyorConfig:
        """The same belt seen from ``t0_s`` on: its stops on a time axis starting there (stops
        over by then dropped; one under way kept, starting before 0)."""
        t0 = check_number(t0_s, "t0_s")
        end = 2 * self.ramp_s
        return dataclasses.replace(self, stops=tuple((a - t0, d) for a, d in self.stops
                                                     if a + d + end > t0))

    def speed_at(self, t_s) -> np.ndarray:
        """The belt's nominal speed in [mm/s] at times ``t_s`` (stops included, no jitter)."""
        t = np.asarray(t_s, dtype=float)
        f = np.ones_like(t)
        r = self.ramp_s
        for start, dwell in self.stops:
            tau = t - start
            f = np.minimum(f, np.clip(np.maximum(1 - tau / r, (tau - r - dwell) / r), 0.0, 1.0))
        return self.speed_mm_s * f

    def travel_mm(self, t_s, *, rng: np.random.Generator | None = None) -> np.ndarray:
        """Belt travel in [mm] since t = 0 at the ascending times ``t_s`` (K,) in [s].

        Without ``rng`` the belt runs at exactly ``speed_mm_s`` but for its ``stops`` (exact:
        ``speed * running_s(t)``). With it the speed jitters: ``v (1 + jitter_frac g(t))`` with
        ``g`` a unit Gauss-Markov process of correlation time ``jitter_tau_s`` (stationary
        start), integrated step by step.
        """
        t = np.asarray(t_s, dtype=float).ravel()
        if t.size == 0 or not np.isfinite(t).all() or t[0] < 0 or np.any(np.diff(t) < 0):
            raise InputError("t_s must be finite, >= 0 and ascending")
        run = self.running_s(t) - self.running_s(0.0) if self.stops else t
        if rng is None or self.jitter_frac == 0:
            return self.speed_mm_s * run
        dt = np.diff(t, prepend=0.0)
        a = np.exp(-dt / self.jitter_tau_s)
        w = rng.standard_normal(len(t))
        g = np.empty(len(t))
        g_prev = rng.standard_normal()
        for k in range(len(t)):  # Gauss-Markov: cheap, K ~ 1e3
            g_prev = a[k] * g_prev + math.sqrt(1.0 - a[k] * a[k]) * w[k]
            g[k] = g_prev
        v = self.speed_mm_s * np.clip(1.0 + self.jitter_frac * g, 0.0, None)
        return np.cumsum(v * np.diff(run, prepend=0.0))


@dataclass(frozen=True)
class SolePose:
    """Where a sole sits on the belt: sole frame -> belt frame, a planar pose.

    Attributes:
        x_mm, y_mm: position of the sole frame's origin in the belt frame in [mm].
        yaw_deg: rotation about +z in [deg] (0: toe pointing downstream, +x).
    """

    x_mm: float = 0.0
    y_mm: float = 0.0
    yaw_deg: float = 0.0

    def __post_init__(self):
        for name in ("x_mm", "y_mm", "yaw_deg"):
            check_number(getattr(self, name), name)

    @classmethod
    def random(cls, rng: np.random.Generator, *, max_x_mm: float = 20.0, max_y_mm: float = 30.0,
               max_yaw_deg: float = 30.0) -> SolePose:
        """A pose drawn uniformly within +-max_x_mm, +-max_y_mm and +-max_yaw_deg."""
        if not isinstance(rng, np.random.Generator):
            raise InputError(f"rng must be a numpy.random.Generator, got {type(rng).__name__}")
        x, y, yaw = rng.uniform(-1.0, 1.0, 3) * [max_x_mm, max_y_mm, max_yaw_deg]
        return cls(float(x), float(y), float(yaw))

    @property
    def rotation(self) -> np.ndarray:
        """(3, 3) rotation sole -> belt."""
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    @property
    def quaternion_xyzw(self) -> tuple[float, float, float, float]:
        """The yaw as a quaternion (x, y, z, w)."""
        h = math.radians(self.yaw_deg) / 2.0
        return (0.0, 0.0, math.sin(h), math.cos(h))

    @property
    def translation_mm(self) -> np.ndarray:
        """(3,) the sole frame's origin in the belt frame in [mm]."""
        return np.array([self.x_mm, self.y_mm, 0.0])

    def to_belt(self, points_sole: np.ndarray) -> np.ndarray:
        """(N, 3) points in the sole frame -> belt frame, mm."""
        return self._apply(points_sole, 1.0, self.translation_mm, after=True)

    def to_sole(self, points_belt: np.ndarray) -> np.ndarray:
        """(N, 3) points in the belt frame -> sole frame, mm."""
        return self._apply(points_belt, -1.0, -self.translation_mm, after=False)

    def _apply(self, points, sign, shift, *, after):
        # Written out rather than ``p @ R.T``: a threaded BLAS call for a 3x3 is slower and
        # erratic on a loaded machine.
        p = np.asarray(points, dtype=float)
        if p.ndim != 2 or p.shape[1] != 3:
            raise InputError(f"Expected points of shape (N, 3), got {p.shape}")
        if not after:
            p = p + shift
        c, s = math.cos(math.radians(self.yaw_deg)), sign * math.sin(math.radians(self.yaw_deg))
        out = np.empty_like(p)
        out[:, 0] = c * p[:, 0] - s * p[:, 1]
        out[:, 1] = s * p[:, 0] + c * p[:, 1]
        out[:, 2] = p[:, 2]
        if after:
            out += shift
        return out


class Conveyor:
    """The belt loaded into a :class:`~cell.world.World`, its encoder and the soles it carries.

    Args:
        world: the PyBullet world to load the belt into (the caller owns and closes it).
        config: belt settings; the belt box in the URDF must match its width and length.

    Attributes:
        body: the belt's PyBullet body id.
        belt_lo, belt_hi: (3,) corners of the belt's collision box, world frame, mm (top z = 0).

    Raises:
        InputError: the URDF is missing, or its belt does not match ``config``.
    """

    def __init__(self, world: World, config: ConveyorConfig = ConveyorConfig()):
        from .world import World

        if not isinstance(world, World):
            raise InputError(f"world must be a cell.world.World, got {type(world).__name__}")
        if not isinstance(config, ConveyorConfig):
            raise InputError(f"config must be a ConveyorConfig, got {type(config).__name__}")
        self.world, self.config = world, config
        path = Path(config.urdf) if config.urdf else URDF_PATH
        self.body = world.load_urdf(path)
        boxes = world.collision_boxes(self.body)
        if len(boxes) != 1:
            raise InputError(f"{path}: the base link must have exactly one collision box (the "
                             f"belt), found {len(boxes)}")
        size, centre, orientation = boxes[0]
        if not np.allclose(orientation, (0, 0, 0, 1), atol=1e-9):
            raise InputError(f"{path}: the belt box must not be rotated")
        self.belt_lo, self.belt_hi = centre - size / 2, centre + size / 2  # world, mm
        if abs(self.belt_hi[2]) > 1e-6:
            raise InputError(f"{path}: the belt's top must be at z = 0, it is at "
                             f"{self.belt_hi[2]:.3f} mm")
        for name, want, got in (("belt_length_mm", config.belt_length_mm, size[0]),
                                ("belt_width_mm", config.belt_width_mm, size[1])):
            if abs(want - got) > 1e-6:
                raise InputError(f"ConveyorConfig.{name} = {want} but the belt in {path} is "
                                 f"{got:.1f} mm: edit the URDF or pass its path as urdf=")
        self._encoder = 0.0
        self._carried: dict[int, tuple[Sole, SolePose]] = {}

    # -- encoder -----------------------------------------------------------------------------
    @property
    def encoder_mm(self) -> float:
        """Belt travel since the start in [mm] (what the encoder reads)."""
        return self._encoder

    def move_to(self, encoder_mm: float) -> None:
        """Set the belt travel to ``encoder_mm`` and move every carried sole with it."""
        self._encoder = check_number(encoder_mm, "encoder_mm")
        for body, (_, pose) in self._carried.items():
            self.world.set_pose(body, pose.translation_mm + [self._encoder, 0.0, 0.0],
                                pose.quaternion_xyzw)

    def advance(self, dt_s: float) -> float:
        """Run the belt for ``dt_s`` seconds at the set speed; returns the new encoder reading."""
        dt = check_number(dt_s, "dt_s", low=0.0)
        self.move_to(self._encoder + self.config.speed_mm_s * dt)
        return self._encoder

    # -- frames ------------------------------------------------------------------------------
    def belt_to_world(self, points_belt: np.ndarray, encoder_mm: float | None = None) -> np.ndarray:
        """(N, 3) belt-frame points -> world frame at ``encoder_mm`` (default: now), mm."""
        e = self._encoder if encoder_mm is None else encoder_mm
        return np.asarray(points_belt, dtype=float) + [e, 0.0, 0.0]

    def world_to_belt(self, points_world: np.ndarray, encoder_mm: float | None = None) -> np.ndarray:
        """(N, 3) world-frame points -> belt frame at ``encoder_mm`` (default: now), mm."""
        e = self._encoder if encoder_mm is None else encoder_mm
        return np.asarray(points_world, dtype=float) - [e, 0.0, 0.0]

    # -- soles -------------------------------------------------------------------------------
    def place(self, sole: Sole, pose: SolePose = SolePose()) -> int:
        """Put a sole on the belt as a static PyBullet body; returns its body id.

        Raises:
            MeshError: the sole (at that pose) does not fit across the belt.
        """
        if not isinstance(sole, Sole):
            raise InputError(f"sole must be a Sole, got {type(sole).__name__}")
        if not isinstance(pose, SolePose):
            raise InputError(f"pose must be a SolePose, got {type(pose).__name__}")
        y = pose.to_belt(sole.vertices)[:, 1]
        half = self.config.belt_width_mm / 2
        if y.min() < -half or y.max() > half:
            raise MeshError(f"sole at {pose} spans y = {y.min():.1f} .. {y.max():.1f} mm: larger "
                            f"than the belt ({self.config.belt_width_mm:.0f} mm wide)", sole.source)
        if sole.extent_mm[0] > self.config.belt_length_mm:
            raise MeshError(f"sole is {sole.extent_mm[0]:.0f} mm long: longer than the belt",
                            sole.source)
        body = self.world.add_mesh(sole.vertices, sole.faces,
                                   pose.translation_mm + [self._encoder, 0.0, 0.0],
                                   pose.quaternion_xyzw)
        self._carried[body] = (sole, pose)
        logger.debug("sole body %d placed at %s (encoder %.1f mm)", body, pose, self._encoder)
        return body

    def remove(self, body: int) -> None:
        """Take a carried sole off the belt (and out of the world)."""
        self._check(body)
        del self._carried[body]
        self.world.remove(body)

    @property
    def carried(self) -> tuple[int, ...]:
        """Body ids of the soles on the belt."""
        return tuple(self._carried)

    def sole(self, body: int) -> Sole:
        """The Sole a carried body was made from."""
        return self._check(body)[0]

    def pose(self, body: int) -> SolePose:
        """The belt-frame pose of a carried sole."""
        return self._check(body)[1]

    def _check(self, body):
        if body not in self._carried:
            raise InputError(f"body {body} is not a sole on this conveyor (carried: "
                             f"{list(self._carried)})")
        return self._carried[body]
