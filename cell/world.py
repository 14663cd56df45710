"""The PyBullet world of the cell, and the one place where millimetres become metres.

The library works in millimetres and seconds; PyBullet and URDF files work in metres. Every
call into PyBullet goes through :class:`World`, which converts at its boundary with
:func:`to_m` / :func:`to_mm`, except the IK's inner loop (:mod:`cell.ik`, which calls PyBullet's
kinematics directly, in metres, for speed). Quaternions are PyBullet's (x, y, z, w).

A :class:`World` owns one physics client (DIRECT by default, GUI on request) and passes its
client id to every PyBullet call; it never touches PyBullet's global default connection.

pybullet is imported here, once, without the build-time banner it writes to stderr (the CLI's
error channel); the other modules that call PyBullet take it from here (``from .world import
pb``), and only the stages that simulate import this module (``import cell`` does not).
"""

from __future__ import annotations

import gc
import logging
import os
import sys
from dataclasses import dataclass

import numpy as np

from .errors import InputError, SimulationError


def _import_pybullet_quietly():
    """Import pybullet without the build-time banner it writes to stderr (the CLI's error channel)."""
    if "pybullet" in sys.modules:
        return sys.modules["pybullet"]
    sys.stderr.flush()
    try:
        saved, null = os.dup(2), os.open(os.devnull, os.O_WRONLY)
    except OSError:  # no usable fd 2 (embedded interpreters): import plainly
        import pybullet

        return pybullet
    os.dup2(null, 2)
    try:
        import pybullet

    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(null)
    return pybullet


pb = _import_pybullet_quietly()

__all__ = ["M_PER_MM", "to_m", "to_mm", "World", "RayHits", "ClosestPoints", "JointInfo",
           "TopView", "check_display"]

logger = logging.getLogger(__name__)

M_PER_MM = 1e-3
"""Metres per millimetre: the only unit conversion of the library."""

# rayTestBatch takes at most MAX_RAY_INTERSECTION_BATCH_SIZE rays per call, and a batch of exactly
# that size given as numpy arrays was seen to return no results silently: stay below it.
_RAY_CHUNK = pb.MAX_RAY_INTERSECTION_BATCH_SIZE - 1


def to_m(x_mm) -> np.ndarray:
    """Lengths in mm -> m (float array of the same shape)."""
    return np.asarray(x_mm, dtype=float) * M_PER_MM


def to_mm(x_m) -> np.ndarray:
    """Lengths in m -> mm (float array of the same shape)."""
    return np.asarray(x_m, dtype=float) / M_PER_MM


@dataclass(frozen=True)
class RayHits:
    """Results of a batch of ray tests, one row per ray.

    Attributes:
        body: (N,) int, PyBullet body id hit, -1 where nothing was hit.
        link: (N,) int, link index hit (-1 for the base or no hit).
        fraction: (N,) hit fraction along the ray in [0, 1]; 1 where nothing was hit.
        position: (N, 3) hit point in mm, world frame (NaN-free: the ray end where no hit).
        normal: (N, 3) unit surface normal at the hit, world frame (zeros where no hit).
    """

    body: np.ndarray
    link: np.ndarray
    fraction: np.ndarray
    position: np.ndarray
    normal: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        """(N,) bool, True where the ray hit a body."""
        return self.body >= 0


@dataclass(frozen=True)
class ClosestPoints:
    """Pairs of nearest points between two bodies, one row per pair within the asked distance.

    Attributes:
        link_a, link_b: (K,) int link indices on body A and body B (-1: the base).
        distance_mm: (K,) signed distance in mm (negative: penetration depth).
        position_a_mm, position_b_mm: (K, 3) the points on A and on B, mm, world frame.
    """

    link_a: np.ndarray
    link_b: np.ndarray
    distance_mm: np.ndarray
    position_a_mm: np.ndarray
    position_b_mm: np.ndarray


@dataclass(frozen=True)
class JointInfo:
    """One joint of a body, as its URDF gave it to PyBullet.

    Attributes:
        index: PyBullet joint index (= the index of its child link).
        name: the joint's URDF name; ``link_name`` its child link's.
        kind: ``"revolute"``, ``"prismatic"``, ``"fixed"``, ``"spherical"``, ``"planar"``, ...
        parent_index: index of the parent link (-1: the base).
        lower, upper: position limits in PyBullet's joint unit (rad; m for a prismatic joint);
            -inf, +inf for a joint without limits (a continuous joint).
        effort_limit: in [N m] (N for a prismatic joint).
        velocity_limit: in [rad/s] (m/s for a prismatic joint).
        axis: (3,) the joint axis in its child link's frame (unit vector, or zeros if fixed).
    """

    index: int
    name: str
    kind: str
    link_name: str
    parent_index: int
    lower: float
    upper: float
    effort_limit: float
    velocity_limit: float
    axis: tuple[float, float, float]


@dataclass(frozen=True)
class TopView:
    """An orthographic image of the world seen from straight above (looking down -z).

    +x points right and +y up in the image; row 0 is the top row. :meth:`pixels` gives
    continuous coordinates: pixel (column c, row r) spans [c, c + 1) x [r, r + 1).

    Attributes:
        rgb: (H, W, 3) uint8 colours.
        body: (H, W) int body id seen at each pixel (-1: none).
        centre_mm: (2,) world x, y at the image centre, mm.
        half_size_mm: (2,) half the width and height the image spans in the world, mm.
    """

    rgb: np.ndarray
    body: np.ndarray
    centre_mm: np.ndarray
    half_size_mm: np.ndarray

    def pixels(self, points_mm) -> np.ndarray:
        """(N, 2) continuous pixel coordinates (column, row) of (N, 3) world points in mm."""
        p = np.asarray(points_mm, dtype=float).reshape(-1, 3)
        height, width = self.body.shape
        u = (p[:, :2] - self.centre_mm) / self.half_size_mm  # -1..1 across the image
        return np.column_stack([(u[:, 0] + 1) / 2 * width, (1 - u[:, 1]) / 2 * height])


def check_display() -> None:
    """Check that an X display answers before PyBullet's GUI is asked for one: without it
    PyBullet prints "cannot connect to X server" and ends the whole process (status 1).

    Raises:
        SimulationError: ``DISPLAY`` is unset, malformed, or nothing answers there.
    """
    import socket

    if sys.platform in ("darwin", "win32"):  # PyBullet's GUI uses the native window system there
        return
    display = os.environ.get("DISPLAY", "")
    if not display:
        raise SimulationError("the PyBullet GUI needs a display and DISPLAY is not set "
                              "(run without --gui, or under xvfb-run)")
    host, _, rest = display.rpartition(":")
    try:
        number = int(rest.split(".")[0])
    except ValueError:
        raise SimulationError(f"the PyBullet GUI needs a display; DISPLAY={display!r} is not "
                              "HOST:NUMBER") from None
    try:
        if host in ("", "unix") or host.startswith("/"):
            path = host if host.startswith("/") else f"/tmp/.X11-unix/X{number}"
            with socket.socket(socket.AF_UNIX, socket.SOCK_STREAM) as sock:
                sock.settimeout(2.0)
                try:
                    sock.connect(path)
                except OSError:  # Linux's abstract socket of the same name
                    sock.connect("\0" + path)
        else:
            with socket.create_connection((host, 6000 + number), timeout=2.0):
                pass
    except OSError as exc:
        raise SimulationError(f"the PyBullet GUI needs a display; none answers at "
                              f"DISPLAY={display} ({exc.strerror or exc})") from None


class World:
    """One PyBullet physics client and the cell's bodies in it; a context manager.

    Args:
        gui: open the PyBullet GUI instead of DIRECT mode.
        timestep_s: fixed physics step in [s].
        gravity_mm_s2: gravity vector in [mm/s^2], world frame (z up).
    """

    def __init__(self, gui: bool = False, timestep_s: float = 1e-3,
                 gravity_mm_s2=(0.0, 0.0, -9810.0)):
        self.client = -1
        if not timestep_s > 0:
            raise InputError(f"timestep_s must be > 0, got {timestep_s}")
        self.gui = gui
        self.timestep_s = float(timestep_s)
        if gui:
            from .quiet import to_log

            check_display()
            with to_log(logger):  # the GUI's OpenGL report on stdout
                self.client = pb.connect(pb.GUI)
        else:
            self.client = pb.connect(pb.DIRECT)
        if self.client < 0:
            raise SimulationError("could not connect to PyBullet" + (" (GUI needs a display)" if gui else ""))
        pb.setTimeStep(self.timestep_s, physicsClientId=self.client)
        pb.setGravity(*to_m(gravity_mm_s2), physicsClientId=self.client)
        self.gravity_mm_s2 = np.asarray(gravity_mm_s2, dtype=float)
        logger.debug("PyBullet client %d connected (%s)", self.client, "GUI" if gui else "DIRECT")

    # -- connection -------------------------------------------------------------------------
    def close(self) -> None:
        """Disconnect the client (idempotent)."""
        if self.client is not None and self.client >= 0:
            try:
                pb.disconnect(physicsClientId=self.client)
            except pb.error:  # already gone
                pass
            self.client = -1

    def __enter__(self) -> World:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __del__(self):  # pragma: no cover - safety net only
        try:
            self.close()
        except Exception:
            pass

    # -- bodies ----------------------------------------------------------------------------
    def load_urdf(self, path: str | os.PathLike, position_mm=(0.0, 0.0, 0.0),
                  orientation_xyzw=(0.0, 0.0, 0.0, 1.0), *, fixed: bool = True,
                  inertia_from_file: bool = False) -> int:
        """Load a URDF with its base at a pose given in mm; returns the body id.

        Args:
            inertia_from_file: use the URDF's inertia tensors (PyBullet otherwise computes them
                from the collision shapes).

        Raises:
            InputError: the file is missing or a folder, or PyBullet cannot parse it.
        """
        from .io import check_readable
        from .quiet import to_log

        path = check_readable(path, "URDF file")
        flags = pb.URDF_USE_INERTIA_FROM_FILE if inertia_from_file else 0
        try:  # PyBullet's b3Warning lines (no inertia, no axis...) go to the log, not stdout
            with to_log(logger):
                return pb.loadURDF(str(path), to_m(position_mm).tolist(), list(orientation_xyzw),
                                   useFixedBase=fixed, flags=flags, physicsClientId=self.client)
        except pb.error as exc:
            raise InputError(f"{path}: PyBullet cannot load this URDF ({exc})") from None

    def add_mesh(self, vertices_mm: np.ndarray, faces: np.ndarray, position_mm=(0.0, 0.0, 0.0),
                 orientation_xyzw=(0.0, 0.0, 0.0, 1.0), *, rgba=(0.85, 0.8, 0.7, 1.0)) -> int:
        """Add a static triangle mesh (concave allowed) as a body; returns the body id.

        Args:
            vertices_mm: (V, 3) vertices in mm, in the body's own frame.
            faces: (F, 3) vertex indices, counter-clockwise seen from outside.
            position_mm: (3,) body origin in the world, mm.
            orientation_xyzw: (4,) body orientation, quaternion (x, y, z, w).
        """
        v = to_m(vertices_mm).reshape(-1, 3)
        f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
        if len(v) == 0 or len(f) == 0:
            raise InputError("mesh has no vertices or no faces")
        # ~60 k small lists: they would set off a full garbage collection (~0.1 s) now and then
        was = gc.isenabled()
        gc.disable()
        try:
            vl, fl = v.tolist(), f.ravel().tolist()  # once for both shapes
            # the same triangle mesh either way (ray hits identical); forced, PyBullet skips
            # work that costs the default sole 22 ms of its 86 (a one-off timing)
            col = pb.createCollisionShape(pb.GEOM_MESH, vertices=vl, indices=fl,
                                          flags=pb.GEOM_FORCE_CONCAVE_TRIMESH,
                                          physicsClientId=self.client)
            vis = pb.createVisualShape(pb.GEOM_MESH, vertices=vl, indices=fl, rgbaColor=list(rgba),
                                       physicsClientId=self.client)
        finally:
            if was:
                gc.enable()
        if col < 0:
            raise SimulationError("PyBullet could not create a collision shape from the mesh")
        return pb.createMultiBody(0.0, col, vis, to_m(position_mm).tolist(), list(orientation_xyzw),
                                  physicsClientId=self.client)

    def disable_collisions(self, body_a: int, body_b: int) -> None:
        """Let two bodies pass through each other: no contacts between any of their links.

        Ray tests still see both. Used for the position-controlled arm against the sole and the
        belt, whose contact pairs (a 61 k-triangle mesh) otherwise cost ~1 ms per physics step.
        """
        links = lambda b: range(-1, pb.getNumJoints(b, physicsClientId=self.client))  # noqa: E731
        for la in links(body_a):
            for lb in links(body_b):
                pb.setCollisionFilterPair(body_a, body_b, la, lb, 0, physicsClientId=self.client)

    def add_box(self, size_mm, position_mm, orientation_xyzw=(0.0, 0.0, 0.0, 1.0), *,
                rgba=(0.35, 0.37, 0.4, 1.0)) -> int:
        """Add a static box body (e.g. the robot's stand); returns the body id.

        Args:
            size_mm: (3,) full box sizes along its own x, y, z, mm.
            position_mm: (3,) the box centre in the world, mm.
            orientation_xyzw: (4,) box orientation, quaternion (x, y, z, w).
        """
        size = np.asarray(size_mm, dtype=float)
        if size.shape != (3,) or not np.all(size > 0):
            raise InputError(f"box size must be 3 positive lengths in mm, got {size_mm}")
        half = to_m(size / 2).tolist()
        col = pb.createCollisionShape(pb.GEOM_BOX, halfExtents=half, physicsClientId=self.client)
        vis = pb.createVisualShape(pb.GEOM_BOX, halfExtents=half, rgbaColor=list(rgba),
                                   physicsClientId=self.client)
        return pb.createMultiBody(0.0, col, vis, to_m(position_mm).tolist(), list(orientation_xyzw),
                                  physicsClientId=self.client)

    def bodies(self) -> list[int]:
        """The ids of every body in the world."""
        n = pb.getNumBodies(physicsClientId=self.client)
        return [pb.getBodyUniqueId(i, physicsClientId=self.client) for i in range(n)]

    def aabb(self, body: int, link: int = -1) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding box of a body's link (-1: the base): ((3,) low, (3,) high
        corners in mm, world frame; a mesh's box is padded by PyBullet's 1 mm collision margin)."""
        lo, hi = pb.getAABB(body, link, physicsClientId=self.client)
        return to_mm(lo), to_mm(hi)

    def collision_boxes(self, body: int, link: int = -1) -> list[tuple[np.ndarray, np.ndarray,
                                                                          np.ndarray]]:
        """The box collision shapes of a body's link (-1: the base), as
        ``(size_mm (3,), centre_mm (3,), orientation_xyzw (4,))`` in the link's inertial frame."""
        shapes = pb.getCollisionShapeData(body, link, physicsClientId=self.client)
        return [(to_mm(s[3]), to_mm(s[5]), np.asarray(s[6], dtype=float))
                for s in shapes if s[2] == pb.GEOM_BOX]

    def closest_points(self, body_a: int, body_b: int, max_distance_mm: float, *,
                       link_a: int | None = None, link_b: int | None = None) -> ClosestPoints:
        """The pairs of points of two bodies (or of two links of one body) closer than
        ``max_distance_mm``, at the current joint positions (PyBullet ``getClosestPoints``).

        One row per pair of collision shapes (per triangle of a mesh) within the distance; a
        negative distance is a penetration depth. The bodies need not be able to collide with
        each other (``disable_collisions`` does not hide them here).

        Args:
            body_a, body_b: the bodies (the same body, with both links given, for self-distance).
            max_distance_mm: pairs farther apart than this are not reported, mm.
            link_a, link_b: only this link of ``body_a`` / ``body_b`` (-1: the base); None: all.
        """
        kw = {}
        if link_a is not None:
            kw["linkIndexA"] = int(link_a)
        if link_b is not None:
            kw["linkIndexB"] = int(link_b)
        res = pb.getClosestPoints(body_a, body_b, float(to_m(max_distance_mm)),
                                  physicsClientId=self.client, **kw)
        n = len(res)
        return ClosestPoints(np.fromiter((r[3] for r in res), np.int64, n),
                             np.fromiter((r[4] for r in res), np.int64, n),
                             to_mm(np.fromiter((r[8] for r in res), float, n)),
                             to_mm(np.array([r[5] for r in res], dtype=float).reshape(n, 3)),
                             to_mm(np.array([r[6] for r in res], dtype=float).reshape(n, 3)))

    def link_aabbs(self, body: int, links) -> tuple[np.ndarray, np.ndarray]:
        """Axis-aligned bounding boxes of links (-1: the base) at the current joint positions:
        ((K, 3) low corners, (K, 3) high corners) in mm, world frame."""
        boxes = [pb.getAABB(body, int(link), physicsClientId=self.client) for link in links]
        if not boxes:
            return np.empty((0, 3)), np.empty((0, 3))
        return to_mm([b[0] for b in boxes]), to_mm([b[1] for b in boxes])

    def inertia(self, body: int, link: int = -1) -> tuple[float, np.ndarray]:
        """A link's (-1: the base's) mass in [kg] and principal moments of inertia (3,) in
        [kg m^2], as PyBullet simulates them."""
        info = pb.getDynamicsInfo(body, link, physicsClientId=self.client)
        return float(info[0]), np.asarray(info[2], dtype=float)

    def set_inertia(self, body: int, link: int, moments_kg_m2) -> None:
        """Set a link's principal moments of inertia (3,) in [kg m^2]."""
        pb.changeDynamics(body, link, localInertiaDiagonal=[float(v) for v in moments_kg_m2],
                          physicsClientId=self.client)

    def inverse_dynamics(self, body: int, q, qd, qdd) -> np.ndarray:
        """Joint torques in [N m] (forces in N for prismatic joints) that give the joint
        accelerations ``qdd`` at positions ``q`` and velocities ``qd`` under the world's
        gravity (PyBullet ``calculateInverseDynamics``, fixed base). Every argument has one
        value per movable joint of the body, in index order (rad, rad/s, rad/s^2)."""
        tau = pb.calculateInverseDynamics(body, [float(x) for x in q], [float(x) for x in qd],
                                          [float(x) for x in qdd], physicsClientId=self.client)
        return np.asarray(tau, dtype=float)

    def has_collision_shape(self, body: int, link: int = -1) -> bool:
        """Whether a link (-1: the base) has any collision geometry."""
        return bool(pb.getCollisionShapeData(body, link, physicsClientId=self.client))

    def remove(self, body: int) -> None:
        """Remove a body from the world."""
        pb.removeBody(body, physicsClientId=self.client)

    def set_pose(self, body: int, position_mm, orientation_xyzw=(0.0, 0.0, 0.0, 1.0)) -> None:
        """Teleport a body's base to a pose (mm, quaternion xyzw)."""
        pb.resetBasePositionAndOrientation(body, to_m(position_mm).tolist(), list(orientation_xyzw),
                                           physicsClientId=self.client)

    def pose(self, body: int) -> tuple[np.ndarray, np.ndarray]:
        """A body's base pose: ((3,) position in mm, (4,) quaternion xyzw)."""
        p, q = pb.getBasePositionAndOrientation(body, physicsClientId=self.client)
        return to_mm(p), np.asarray(q, dtype=float)

    def step(self, n: int = 1) -> None:
        """Advance the physics by ``n`` fixed steps."""
        for _ in range(n):
            pb.stepSimulation(physicsClientId=self.client)

    # -- ray casting ------------------------------------------------------------------------
    def ray_test(self, from_mm: np.ndarray, to_mm_: np.ndarray, *, threads: int = 0) -> RayHits:
        """Cast rays against every body of the world (PyBullet ``rayTestBatch``).

        Args:
            from_mm: (N, 3) ray starts in mm, world frame.
            to_mm_: (N, 3) ray ends in mm, world frame.
            threads: PyBullet's numThreads: 0 = all cores, 1 = one thread.

        Returns:
            RayHits with one row per ray (the first hit along each ray).
        """
        a, b, res = self._ray_batch(from_mm, to_mm_, threads)
        n = len(a)
        body = np.array([r[0] for r in res], dtype=np.int64).reshape(n)
        link = np.full(n, -1, dtype=np.int64)
        frac = np.ones(n)
        nrm = np.zeros((n, 3))
        hit = np.flatnonzero(body >= 0)
        if hit.size:  # only the rays that hit carry data worth converting (measured: 1.3-2x)
            rows = [res[i] for i in hit.tolist()]
            link[hit] = [r[1] for r in rows]
            frac[hit] = [r[2] for r in rows]
            b[hit] = [r[3] for r in rows]
            nrm[hit] = [r[4] for r in rows]
        b /= M_PER_MM  # misses keep the ray end
        return RayHits(body, link, frac, b, nrm)

    def ray_first_hits(self, from_mm: np.ndarray, to_mm_: np.ndarray, *,
                       threads: int = 0) -> tuple[np.ndarray, np.ndarray]:
        """The lean form of :meth:`ray_test`: (N,) body ids (-1: no hit) and (N,) hit fractions
        (1 where nothing was hit). The hit point is ``from + fraction (to - from)``. For small
        batches (a dispenser's droplets: ~10 rays a step) this costs a fraction of ray_test's
        conversion of every result field (benchmarks/bench_dispenser.py)."""
        _, _, res = self._ray_batch(from_mm, to_mm_, threads)
        n = len(res)
        body = np.fromiter((r[0] for r in res), np.int64, n)
        frac = np.fromiter((r[2] for r in res), float, n)
        frac[body < 0] = 1.0
        return body, frac

    def _ray_batch(self, from_mm, to_mm_, threads):
        """(starts m, ends m, pybullet's result tuples) of a batch, chunked below the limit."""
        a = np.multiply(from_mm, M_PER_MM, dtype=float).reshape(-1, 3)
        b = np.multiply(to_mm_, M_PER_MM, dtype=float).reshape(-1, 3)
        if a.shape != b.shape:
            raise InputError(f"ray starts {a.shape} and ends {b.shape} differ in shape")
        n = len(a)
        res = []
        for s in range(0, n, _RAY_CHUNK):
            res += pb.rayTestBatch(a[s:s + _RAY_CHUNK], b[s:s + _RAY_CHUNK], numThreads=threads,
                                   physicsClientId=self.client)
        if len(res) != n:
            raise SimulationError(f"rayTestBatch returned {len(res)} results for {n} rays")
        return a, b, res

    # -- joints and links ---------------------------------------------------------------------
    def joint_infos(self, body: int) -> tuple[JointInfo, ...]:
        """Every joint of a body, in PyBullet's index order."""
        kinds = {pb.JOINT_REVOLUTE: "revolute", pb.JOINT_PRISMATIC: "prismatic",
                 pb.JOINT_SPHERICAL: "spherical", pb.JOINT_PLANAR: "planar",
                 pb.JOINT_FIXED: "fixed", pb.JOINT_POINT2POINT: "point2point",
                 pb.JOINT_GEAR: "gear"}
        out = []
        for j in range(pb.getNumJoints(body, physicsClientId=self.client)):
            info = pb.getJointInfo(body, j, physicsClientId=self.client)
            lower, upper = float(info[8]), float(info[9])
            if lower > upper:  # PyBullet reports a joint without limits as lower 0, upper -1
                lower, upper = -np.inf, np.inf
            ax, ay, az = (float(x) for x in info[13])
            out.append(JointInfo(info[0], info[1].decode(), kinds.get(info[2], str(info[2])),
                                 info[12].decode(), info[16], lower, upper, float(info[10]),
                                 float(info[11]), (ax, ay, az)))
        return tuple(out)

    def base_name(self, body: int) -> str:
        """The URDF name of a body's base link."""
        return pb.getBodyInfo(body, physicsClientId=self.client)[0].decode()

    def set_joint_positions(self, body: int, joints, q) -> None:
        """Teleport joints (indices) to positions ``q`` (rad; m for prismatic), at rest."""
        pb.resetJointStatesMultiDof(body, list(joints), [[float(x)] for x in q],
                                    [[0.0]] * len(joints), physicsClientId=self.client)

    def joint_positions(self, body: int, joints) -> np.ndarray:
        """(len(joints),) current joint positions (rad; m for prismatic)."""
        states = pb.getJointStates(body, list(joints), physicsClientId=self.client)
        return np.array([s[0] for s in states])

    def link_poses(self, body: int, links) -> tuple[np.ndarray, np.ndarray]:
        """Poses of links' URDF frames at the current joint positions (forward kinematics):
        ((K, 3) positions in mm, (K, 3, 3) rotations), world frame."""
        states = pb.getLinkStates(body, list(links), computeForwardKinematics=1,
                                  physicsClientId=self.client)
        return (to_mm([s[4] for s in states]),
                np.array([_matrix(s[5]) for s in states]).reshape(-1, 3, 3))

    def run_position_control(self, body: int, joints, link: int, q_targets, qd_targets, forces,
                             position_gain: float, velocity_gain: float, *, on_step=None,
                             realtime: bool = False, point_mm=None, point_rotation=None):
        """Drive joints under PyBullet's position control, one physics step per row of targets,
        and read one link's frame after every step.

        At step i PyBullet's motors get the targets ``q_targets[i]``, ``qd_targets[i]`` with
        ``positionGain`` / ``velocityGain`` and at most ``forces``; PyBullet then asks for the
        velocity ``qd* + position_gain (q* - q) / dt`` after the step.

        Args:
            body: the articulated body.
            joints: (dof,) joint indices driven.
            link: index of the link whose URDF frame is read.
            q_targets: (M, dof) position targets (rad; m for prismatic).
            qd_targets: (M, dof) velocity targets.
            forces: (dof,) motor force/torque limits.
            position_gain: PyBullet's per-step ``positionGain`` (dimensionless, <= 1).
            velocity_gain: PyBullet's ``velocityGain``.
            on_step: ``on_step(i, t_s, pos_mm (3,), rot (3, 3), vel_mm_s (3,))`` after step i
                (0-based; ``t_s = (i + 1) * timestep_s``).
            realtime: sleep to keep pace with the wall clock (for the GUI).
            point_mm: (3,) read this point fixed in the link's frame (a TCP offset, mm) instead
                of the link frame's origin.
            point_rotation: (3, 3) and this frame's axes in the link's frame.

        Returns:
            ((M, 3) positions of the point (the link frame's origin by default) in mm, (M, 4)
            orientations xyzw, (M, 3) velocities of the point in [mm/s], wall time of the loop
            in [s]), world frame.
        """
        import time

        cid, joints = self.client, list(joints)
        m, dof = np.shape(q_targets)
        if np.shape(qd_targets) != (m, dof) or np.shape(forces) != (dof,) or dof != len(joints):
            raise InputError(f"targets {np.shape(q_targets)} and {np.shape(qd_targets)}, forces "
                             f"{np.shape(forces)} do not fit {len(joints)} joints")
        ts = np.arange(1, m + 1) * self.timestep_s
        forces = np.asarray(forces, dtype=float).tolist()
        kps, kds = [float(position_gain)] * dof, [float(velocity_gain)] * dof
        qc_l, qd_l = np.asarray(q_targets).tolist(), np.asarray(qd_targets).tolist()
        pos, quat, vel = np.empty((m, 3)), np.empty((m, 4)), np.empty((m, 3))
        com = pb.getLinkState(body, link, physicsClientId=cid)[2]  # COM in the link frame
        offset = None if point_mm is None else to_m(point_mm)
        com_offset = bool(np.linalg.norm(com) > 1e-9) or offset is not None
        rot_off = None if point_rotation is None else np.asarray(point_rotation, dtype=float)
        # the loop runs at 1 kHz (~25 us a step): PyBullet's functions bound once, metres kept
        # until the end
        set_motors, step, link_state = pb.setJointMotorControlArray, pb.stepSimulation, pb.getLinkState
        mode = pb.POSITION_CONTROL
        start = time.perf_counter()
        for i in range(m):
            set_motors(body, joints, mode, targetPositions=qc_l[i], targetVelocities=qd_l[i],
                       forces=forces, positionGains=kps, velocityGains=kds, physicsClientId=cid)
            step(physicsClientId=cid)
            s = link_state(body, link, computeLinkVelocity=1, computeForwardKinematics=1,
                           physicsClientId=cid)
            pos[i], quat[i], vel[i] = s[4], s[5], s[6]
            if offset is not None or on_step is not None:
                rot = _matrix(s[5])
            if offset is not None:
                pos[i] += rot @ offset
            if com_offset:  # PyBullet's link velocity is the COM's; move it to the point
                vel[i] += np.cross(s[7], pos[i] - s[0])
            if on_step is not None:
                on_step(i, float(ts[i]), pos[i] / M_PER_MM,
                        rot if rot_off is None else rot @ rot_off, vel[i] / M_PER_MM)
            if realtime:
                lag = start + ts[i] - time.perf_counter()
                if lag > 0:
                    time.sleep(lag)
        wall = time.perf_counter() - start
        if rot_off is not None:
            from scipy.spatial.transform import Rotation

            quat = (Rotation.from_quat(quat) * Rotation.from_matrix(rot_off)).as_quat()
        return to_mm(pos), quat, to_mm(vel), wall

    # -- camera -------------------------------------------------------------------------------
    def render_top_view(self, body: int, size_px: tuple[int, int], *,
                        margin_mm: float = 15.0) -> TopView:
        """Render the world from straight above, framing a body's bounding box (PyBullet's
        TinyRenderer, orthographic, square pixels).

        Args:
            body: the body to frame (its base link's bounding box).
            size_px: image (width, height) in pixels.
            margin_mm: space around the bounding box, mm (more along one axis for square pixels).
        """
        width, height = (int(v) for v in size_px)
        if width < 1 or height < 1:
            raise InputError(f"image size must be positive pixels, got {size_px}")
        lo, hi = self.aabb(body)
        centre = 0.5 * (lo + hi)
        hx, hy = 0.5 * (hi[0] - lo[0]) + margin_mm, 0.5 * (hi[1] - lo[1]) + margin_mm
        hx, hy = max(hx, hy * width / height), max(hy, hx * height / width)  # square pixels
        eye = to_m([centre[0], centre[1], hi[2] + 500.0])
        view = pb.computeViewMatrix(eye.tolist(), to_m([centre[0], centre[1], lo[2]]).tolist(),
                                    [0.0, 1.0, 0.0], physicsClientId=self.client)
        r, t = to_m(hx), to_m(hy)
        near, far = 0.01, float(eye[2] - to_m(lo[2]) + 0.5)
        proj = np.array([[1 / r, 0, 0, 0], [0, 1 / t, 0, 0],
                         [0, 0, -2 / (far - near), -(far + near) / (far - near)], [0, 0, 0, 1]])
        _, _, rgb, _, seg = pb.getCameraImage(width, height, list(view), proj.T.ravel().tolist(),
                                              renderer=pb.ER_TINY_RENDERER,
                                              physicsClientId=self.client)
        rgb = np.reshape(np.asarray(rgb, dtype=np.uint8), (height, width, 4))[:, :, :3]
        seg = np.reshape(np.asarray(seg, dtype=np.int64), (height, width))
        return TopView(rgb, seg, centre[:2].copy(), np.array([hx, hy]))

    def camera_image(self, eye_mm, target_mm, size_px: tuple[int, int], *, fov_deg: float = 40.0,
                     up=(0.0, 0.0, 1.0)) -> np.ndarray:
        """A perspective picture of the world (PyBullet's TinyRenderer: headless, no GPU).

        Args:
            eye_mm, target_mm: (3,) camera position and the point it looks at, world, mm.
            size_px: image (width, height) in pixels.
            fov_deg: vertical field of view in degrees.

        Returns:
            (H, W, 3) uint8 colours.
        """
        width, height = (int(v) for v in size_px)
        if width < 1 or height < 1:
            raise InputError(f"image size must be positive pixels, got {size_px}")
        eye, target = to_m(eye_mm), to_m(target_mm)
        dist = float(np.linalg.norm(eye - target))
        view = pb.computeViewMatrix(eye.tolist(), target.tolist(), list(up),
                                    physicsClientId=self.client)
        proj = pb.computeProjectionMatrixFOV(fov_deg, width / height, 0.02 * dist, 10.0 * dist,
                                             physicsClientId=self.client)
        _, _, rgb, _, _ = pb.getCameraImage(width, height, view, proj,
                                            renderer=pb.ER_TINY_RENDERER,
                                            physicsClientId=self.client)
        return np.reshape(np.asarray(rgb, dtype=np.uint8), (height, width, 4))[:, :, :3]


def _matrix(quat_xyzw) -> np.ndarray:
    """(3, 3) rotation matrix of a quaternion (x, y, z, w)."""
    return np.array(pb.getMatrixFromQuaternion(quat_xyzw)).reshape(3, 3)
