"""Collisions before execution: the arm's clearance to the stand, the belt, the part and itself
along a joint path.

In a cycle the position-controlled arm has no contacts with the sole or the belt (contacts with
the sole's mesh would cost ~1 ms a physics step), so nothing in the simulation stops a link that
passes through them: this check does, before anything is executed. At configurations of the
joint path no more than ``step_mm`` of link motion apart, every link of the arm is measured
against every obstacle and against the other links of the arm:

- a penetration stops the run: :class:`~cell.errors.CollisionError` names the sample, the link
  and the body (or the two links);
- a clearance under ``warn_clearance_mm`` is a warning (:meth:`Clearance.warnings`).

Two ways of measuring, by what the obstacle is:

- bodies (the stand, the belt, the arm's own links): PyBullet's closest points
  (:meth:`cell.world.World.closest_points`), 20-40 us a query;
- parts, given as points on their surface (the sole, a mesh of 61 k triangles): the signed
  distance of those points to the arm's collision shapes from its URDF (boxes, cylinders,
  spheres exactly; a mesh through its convex hull, as PyBullet collides it: exact inside and
  over a face, up to 30 % low near an edge). PyBullet's closest points against the sole cost
  5 ms a query for the nozzle and 30 ms for the wrist passing over the heel (they test every
  triangle inside a link's bounding box): 8 s for the default cycle; the points, one per mm² of
  surface, give the same distances to within the points' spacing in 0.1-0.3 s.

What may touch: the nozzle tip glues the part (part points within ``tip_allowance_mm`` of the
TCP are not measured); the links that stand on the mount (the base, and the first joint's link
that turns on it) are not measured against it; pairs of links joined by a joint, or as close as
the warning distance already in the URDF's zero pose, are not measured against each other (they
touch by design).

Distances are in mm, in the world frame. This module imports only numpy at module level (the CLI
builds options from :class:`CollisionCheck`).
"""

from __future__ import annotations

import functools
import logging
from collections.abc import Mapping
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .checks import check_array, check_number, check_points
from .errors import CollisionError, InputError, RobotModelError
from .geometry import bounds

if TYPE_CHECKING:
    from .arm import Arm

__all__ = ["CollisionCheck", "Clearance", "Clearances", "check_path", "surface_points"]

logger = logging.getLogger(__name__)

SELF = "self"
"""The name under which the arm's clearance to itself is reported."""


@dataclass(frozen=True)
class CollisionCheck:
    """How the arm's path is checked for collisions before execution.

    Attributes:
        enabled: check at all (off: nothing stops a link that passes through the part).
        warn_clearance_mm: a clearance under this is a warning, mm (and the distance up to which
            clearances are measured: larger ones are reported as "at least this").
        tip_allowance_mm: part surface within this distance of the nozzle tip (the TCP) is not
            measured, mm: the needle dispenses there.
        step_mm: the most any link moves between two checked configurations, mm.
    """

    enabled: bool = True
    warn_clearance_mm: float = 5.0
    tip_allowance_mm: float = 10.0
    step_mm: float = 5.0

    def __post_init__(self):
        if not isinstance(self.enabled, bool):
            raise InputError(f"collisions.enabled must be true or false, got {self.enabled!r}")
        check_number(self.warn_clearance_mm, "collisions.warn_clearance_mm", positive=True,
                     high=200.0)
        check_number(self.tip_allowance_mm, "collisions.tip_allowance_mm", low=0.0, high=500.0)
        check_number(self.step_mm, "collisions.step_mm", low=0.1, high=100.0)


@dataclass(frozen=True)
class Clearance:
    """The smallest distances found between the arm and each obstacle along a joint path.

    Attributes:
        min_mm: {name: smallest clearance in mm}, None where nothing came within
            ``warn_clearance_mm`` (``"self"``: the arm against itself).
        link: {name: the arm's link of that closest approach (``"a / b"`` for self)}.
        sample: {name: the sample index of it}.
        samples: (K,) the sample indices that were checked.
        warn_clearance_mm: the warning distance the check used.
    """

    min_mm: dict
    link: dict
    sample: dict
    samples: np.ndarray
    warn_clearance_mm: float

    @property
    def overall_mm(self) -> float | None:
        """The smallest clearance to anything, mm (None: nothing within the warning distance)."""
        found = [v for v in self.min_mm.values() if v is not None]
        return min(found) if found else None

    def warnings(self) -> tuple[str, ...]:
        """One line per obstacle the arm came closer to than the warning distance."""
        out = []
        for name, d in self.min_mm.items():
            if d is not None and d < self.warn_clearance_mm:
                what = "itself" if name == SELF else f"the {name}"
                out.append(f"clearance: link {self.link[name]} passes {d:.1f} mm from {what} at "
                           f"sample {self.sample[name]} (under {self.warn_clearance_mm:g} mm)")
        return tuple(out)

    def to_dict(self) -> dict:
        """JSON-ready figures (the ``collisions`` entry of ``summary.json``)."""
        return {"checked_samples": int(len(self.samples)),
                "warn_clearance_mm": self.warn_clearance_mm,
                "min_clearance_mm": {n: {"mm": self.min_mm[n], "link": self.link[n],
                                         "sample": self.sample[n]} for n in self.min_mm}}


def surface_points(vertices_mm, faces, spacing_mm: float = 1.0) -> np.ndarray:
    """Points on the surface of a part that the arm can come near, about ``spacing_mm`` apart.

    The faces that face the belt are left out (the part lies on it: a face turned more than
    45 deg down cannot be reached from above). The points are the other faces' corners, and on
    each face with an edge longer than 1.5 times the spacing, rows parallel to its longest edge,
    ``spacing_mm`` apart and sampled at that spacing (a face with shorter edges has every point
    within about the spacing of a corner); then one point is kept per cube of half the spacing.
    Every point of those faces is within 1.25 spacings of a point (0.76 on the default sole).

    Args:
        vertices_mm: (V, 3) vertices, mm, in a z-up frame (the world frame).
        faces: (F, 3) vertex indices, counter-clockwise seen from outside.
        spacing_mm: the spacing, mm.

    Returns:
        (M, 3) points, mm (deterministic: the same mesh gives the same points).
    """
    v = check_points(vertices_mm, "vertices_mm")
    check_number(spacing_mm, "spacing_mm", positive=True)
    f = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    tri = v[f]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    area2 = np.linalg.norm(normal, axis=1)
    keep = (normal[:, 2] > -0.7 * area2) & (area2 > 0)
    tri, area2 = tri[keep], area2[keep]
    used = np.zeros(len(v), bool)
    used[f[keep]] = True
    out = [v[used]]
    edge = np.linalg.norm(np.roll(tri, -1, axis=1) - np.roll(tri, 1, axis=1), axis=2)  # opposite k
    k = np.argmax(edge, axis=1)  # corner c opposite the longest edge a-b
    big = edge[np.arange(len(tri)), k] > 1.5 * spacing_mm
    tri, k, area2 = tri[big], k[big], area2[big]
    rows = np.arange(len(tri))
    c, a, b = tri[rows, k], tri[rows, (k + 1) % 3], tri[rows, (k + 2) % 3]
    length = np.linalg.norm(b - a, axis=1)
    n_rows = np.maximum(1, np.ceil(area2 / length / spacing_mm)).astype(int)  # height / spacing
    n_along = np.ceil(length / spacing_mm).astype(int)
    for nr, na in sorted(set(zip(n_rows.tolist(), n_along.tolist(), strict=True))):
        t, u = [], []
        for j in range(nr):  # row j at height j / nr, its length (1 - j / nr) of the edge's
            m = max(1, int(np.ceil((1 - j / nr) * na)))
            t.append(np.full(m + 1, j / nr))
            u.append(np.linspace(0.0, 1.0, m + 1))
        tt, uu = np.concatenate(t)[None, :, None], np.concatenate(u)[None, :, None]
        sel = (n_rows == nr) & (n_along == na)
        a0, b0, c0 = a[sel, None], b[sel, None], c[sel, None]
        start, stop = a0 + tt * (c0 - a0), b0 + tt * (c0 - b0)
        out.append((start + uu * (stop - start)).reshape(-1, 3))
    pts = np.vstack(out)
    cell = np.floor(pts / (0.5 * spacing_mm)).astype(np.int64)
    lo, hi = bounds(cell)
    cell -= lo
    span = hi - lo + 1
    key = (cell[:, 0] * span[1] + cell[:, 1]) * span[2] + cell[:, 2]
    return pts[np.sort(np.unique(key, return_index=True)[1])]


# -- the arm's collision shapes, from its URDF ----------------------------------------------------
@dataclass(frozen=True)
class _Shape:
    """One collision shape of a link: its frame in the link's frame (mm), what it is, and its
    bounding sphere (centre in the link's frame, radius), mm. A hull's planes are in its frame."""

    link: str
    frame: np.ndarray  # (4, 4), mm
    kind: str  # "box", "cylinder", "sphere", "hull"
    size: np.ndarray  # box: half extents; cylinder: (radius, half length); sphere: (radius,)
    planes: np.ndarray | None  # hull: (P, 4) unit normals and offsets, n.x + d <= 0 inside
    centre: np.ndarray  # in the link's frame
    radius: float
    centre_local: np.ndarray  # in the shape's frame


@functools.lru_cache(maxsize=8)
def _urdf_shapes(urdf: str) -> tuple[_Shape, ...]:
    """Every collision shape of a URDF, in its links' frames (mm). A mesh becomes the convex
    hulls of its connected parts (a VHACD file's parts are its convex pieces), as PyBullet
    collides it."""
    from pathlib import Path

    from scipy.spatial import ConvexHull

    from .arm import _yourdfpy_model
    from .replay import _mesh_file

    out = []
    for link in _yourdfpy_model(urdf).robot.links:
        for col in link.collisions:
            g = col.geometry
            frame = np.eye(4) if col.origin is None else np.array(col.origin, dtype=float)
            frame[:3, 3] *= 1000.0
            # (kind, size, planes, bounding-sphere centre in the shape's frame, radius)
            parts: list[tuple[str, np.ndarray, np.ndarray | None, np.ndarray, float]] = []
            if g.box is not None:
                half = 500.0 * np.asarray(g.box.size, dtype=float)
                parts.append(("box", half, None, np.zeros(3), float(np.linalg.norm(half))))
            elif g.cylinder is not None:
                size = np.array([1000.0 * g.cylinder.radius, 500.0 * g.cylinder.length])
                parts.append(("cylinder", size, None, np.zeros(3), float(np.hypot(*size))))
            elif g.sphere is not None:
                r = 1000.0 * g.sphere.radius
                parts.append(("sphere", np.array([r]), None, np.zeros(3), r))
            elif g.mesh is not None:
                path = _mesh_file(g.mesh.filename, Path(urdf).parent)
                scale = 1.0 if g.mesh.scale is None else np.asarray(g.mesh.scale, dtype=float)
                for piece in _mesh_pieces(path):
                    pts = 1000.0 * piece * scale
                    if len(pts) < 4 or np.linalg.matrix_rank(pts - pts.mean(axis=0)) < 3:
                        continue  # a flat piece has no inside
                    hull = ConvexHull(pts)
                    c = pts[hull.vertices].mean(axis=0)
                    radius = float(np.linalg.norm(pts[hull.vertices] - c, axis=1).max())
                    parts.append(("hull", np.zeros(0), hull.equations, c, radius))
            for kind, size, planes, c, radius in parts:
                out.append(_Shape(link.name, frame, kind, size, planes,
                                  frame[:3, 3] + frame[:3, :3] @ c, radius, c))
    return tuple(out)


def _mesh_pieces(path) -> list[np.ndarray]:
    """The vertex sets PyBullet makes convex hulls of for a collision mesh: one per object
    (``o``) or group (``g``) of an OBJ file (a VHACD file's convex pieces), else the whole
    mesh (STL, DAE...), in the file's units."""
    import trimesh

    if str(path).lower().endswith(".obj"):
        pieces: list[list[list[float]]] = [[]]
        with open(path, errors="replace") as f:
            for line in f:
                if line.startswith(("o ", "g ")) and pieces[-1]:
                    pieces.append([])
                elif line.startswith("v "):
                    pieces[-1].append([float(x) for x in line.split()[1:4]])
        return [np.array(p) for p in pieces if p]
    try:
        mesh = trimesh.load(path, force="mesh")
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise RobotModelError(f"{path}: trimesh cannot read this mesh ({exc})") from exc
    return [np.asarray(getattr(mesh, "vertices", np.empty((0, 3))), dtype=float)]


def _balls(shape: _Shape) -> tuple[np.ndarray, float]:
    """Balls that cover a shape, for picking the part's points near it: ((B, 3) centres in the
    shape's frame, radius). A long box or cylinder gets a row of balls along its long axis (a
    wrist's 170 mm cylinder: 6x fewer points than its one bounding ball)."""
    if shape.kind == "box":
        half = shape.size
    elif shape.kind == "cylinder":
        half = np.array([shape.size[0], shape.size[0], shape.size[1]])
    else:
        return shape.centre_local[None], shape.radius
    axis = int(np.argmax(half))
    others = np.delete(half, axis)
    n = max(1, int(np.ceil(half[axis] / max(others.max(), 1e-9))))
    centres = np.zeros((n, 3))
    centres[:, axis] = (np.arange(n) + 0.5) / n * 2 * half[axis] - half[axis]
    piece = half.copy()
    piece[axis] = half[axis] / n
    return centres, float(np.linalg.norm(piece))


def _sdf(shape: _Shape, p: np.ndarray) -> np.ndarray:
    """(K,) signed distances of (K, 3) points given in the shape's frame (mm; < 0 inside)."""
    if shape.kind == "box":
        q = np.abs(p) - shape.size
        return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    if shape.kind == "cylinder":
        q = np.column_stack([np.hypot(p[:, 0], p[:, 1]) - shape.size[0],
                             np.abs(p[:, 2]) - shape.size[1]])
        return np.linalg.norm(np.maximum(q, 0), axis=1) + np.minimum(q.max(axis=1), 0)
    if shape.kind == "sphere":
        return np.linalg.norm(p, axis=1) - shape.size[0]
    assert shape.planes is not None
    return (p @ shape.planes[:, :3].T + shape.planes[:, 3]).max(axis=1)


# -- the check ---------------------------------------------------------------------------------
class Clearances:
    """The arm's distances to named obstacles and to itself, configuration by configuration.

    Args:
        arm: the arm (its world holds the obstacle bodies).
        bodies: {name: body id} of obstacles measured by PyBullet (``{"stand": 1, "belt": 0}``).
        settings: distances and allowances.
        parts: {name: (M, 3) points on a part's surface, world frame, mm} (:func:`surface_points`
            of the sole's mesh); the nozzle tip may touch them.
        mount: the name, among ``bodies``, of the body the arm's base stands on.
    """

    def __init__(self, arm: Arm, bodies: Mapping[str, int],
                 settings: CollisionCheck = CollisionCheck(), *,
                 parts: Mapping[str, np.ndarray] | None = None, mount: str | None = None):
        from scipy.spatial import cKDTree

        self.arm, self.world, self.settings = arm, arm.world, settings
        self.bodies = dict(bodies)
        parts = dict(parts or {})
        if SELF in self.bodies or SELF in parts:
            raise InputError(f"'{SELF}' names the arm itself, not an obstacle")
        if mount is not None and mount not in self.bodies:
            raise InputError(f"mount {mount!r} is not among the bodies {list(self.bodies)}")
        self.mount = mount
        self.d = settings.warn_clearance_mm
        w, body = self.world, arm.body
        infos = w.joint_infos(body)
        self.names = {-1: w.base_name(body), **{j.index: j.link_name for j in infos}}
        index = {name: k for k, name in self.names.items()}
        self.links = np.array([k for k in self.names if w.has_collision_shape(body, k)], int)
        group = {-1: -1}  # rigid groups: links joined by fixed joints move as one
        for j in infos:
            group[j.index] = group[j.parent_index] if j.kind == "fixed" else j.index
        parent_group = {j.index: group[j.parent_index] for j in infos if j.kind != "fixed"}
        first = [j.index for j in infos if j.kind != "fixed" and group[j.parent_index] == -1]
        self.on_mount = {k for k in self.links.tolist() if group[k] == -1 or group[k] in first}
        self.box_lo, self.box_hi = {}, {}
        for name, b in self.bodies.items():
            self.box_lo[name], self.box_hi[name] = w.aabb(b)
        self.shapes = [s for s in _urdf_shapes(str(arm.urdf)) if s.link in index]
        self.shape_link = np.array([index[s.link] for s in self.shapes], int)
        self.shape_centre = np.array([s.centre for s in self.shapes]).reshape(-1, 3)
        self.shape_radius = np.array([s.radius for s in self.shapes])
        self.balls = [_balls(s) for s in self.shapes]
        self.parts = {}
        for name, pts in parts.items():
            p = check_points(pts, f"parts[{name!r}]")
            self.parts[name] = (p, cKDTree(p), *bounds(p))

        q_now = arm.joints()
        arm.set_joints(arm.reference_rad)
        self.pairs = []  # self pairs measured: not one group, not joined, not close at zero
        for i, a in enumerate(self.links.tolist()):
            for b in self.links[i + 1:].tolist():
                ga, gb = group[a], group[b]
                if ga == gb or parent_group.get(gb) == ga or parent_group.get(ga) == gb:
                    continue
                if len(w.closest_points(body, body, self.d, link_a=a, link_b=b).distance_mm):
                    continue
                self.pairs.append((a, b))
        rows = {k: i for i, k in enumerate(self.links.tolist())}
        self.pair_rows = np.array([(rows[a], rows[b]) for a, b in self.pairs], int).reshape(-1, 2)
        # how far each link's geometry reaches from its frame's origin (for the motion bound)
        self.extent = np.zeros(len(self.names))
        for s, k in zip(self.shapes, self.shape_link, strict=True):
            self.extent[k + 1] = max(self.extent[k + 1], np.linalg.norm(s.centre) + s.radius)
        arm.set_joints(q_now)
        logger.debug("collision check: %d links, %d shapes, %d self pairs", len(self.links),
                     len(self.shapes), len(self.pairs))

    def _link_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """World poses of every link frame, indexed by link index + 1 (the base first): ((L, 3)
        positions mm, (L, 3, 3) rotations)."""
        if not hasattr(self, "_base"):
            from scipy.spatial.transform import Rotation

            self._base = Rotation.from_quat(self.arm.base_orientation_xyzw).as_matrix()
        n = len(self.names) - 1
        p, r = self.world.link_poses(self.arm.body, range(n)) if n else (np.empty((0, 3)),
                                                                          np.empty((0, 3, 3)))
        return np.vstack([self.arm.base_position_mm[None], p]), np.concatenate([self._base[None], r])

    def at(self, q_rad) -> dict:
        """The smallest distances at one configuration (the arm is left there).

        Returns:
            {name: (distance mm, arm link index, other link index)} for every obstacle (and
            ``"self"``) that comes within ``warn_clearance_mm``; others are left out.
        """
        w, body, d = self.world, self.arm.body, self.d
        self.arm.set_joints(q_rad)
        out = {}
        lo, hi = w.link_aabbs(body, self.links)
        for name, other in self.bodies.items():
            near = np.all((lo - d <= self.box_hi[name]) & (hi + d >= self.box_lo[name]), axis=1)
            best = None
            for k in self.links[near].tolist():
                if name == self.mount and k in self.on_mount:
                    continue
                dist = w.closest_points(body, other, d, link_a=k).distance_mm
                if len(dist) and (best is None or dist.min() < best[0]):
                    best = (float(dist.min()), k, -1)
            if best is not None:
                out[name] = best
        if self.parts:
            out.update(self._parts())
        best = None
        ra, rb = self.pair_rows[:, 0], self.pair_rows[:, 1]
        near = np.all((lo[ra] - d <= hi[rb]) & (lo[rb] - d <= hi[ra]), axis=1)
        for i in np.flatnonzero(near).tolist():
            a, b = self.pairs[i]
            dist = w.closest_points(body, body, d, link_a=a, link_b=b).distance_mm
            if len(dist) and (best is None or dist.min() < best[0]):
                best = (float(dist.min()), a, b)
        if best is not None:
            out[SELF] = best
        return out

    def _parts(self) -> dict:
        """Signed distances from the parts' points to the arm's shapes, at the current joints."""
        pos, rot = self._link_frames()
        tool = self.arm.tool_index + 1
        tcp = pos[tool] + rot[tool] @ self.arm.tcp_offset_mm
        d, allow = self.d, self.settings.tip_allowance_mm
        k1 = self.shape_link + 1
        centres = pos[k1] + np.einsum("sij,sj->si", rot[k1], self.shape_centre)
        out = {}
        for name, (pts, tree, p_lo, p_hi) in self.parts.items():
            best = None
            reach = self.shape_radius + d
            near = np.all((centres + reach[:, None] >= p_lo) & (centres - reach[:, None] <= p_hi),
                          axis=1)
            for i in np.flatnonzero(near).tolist():
                s, k = self.shapes[i], int(self.shape_link[i])
                r_l, p_l = rot[k + 1], pos[k + 1]
                r_s = r_l @ s.frame[:3, :3]
                o_s = p_l + r_l @ s.frame[:3, 3]
                ball_c, ball_r = self.balls[i]
                hits = tree.query_ball_point(o_s + ball_c @ r_s.T, ball_r + d)
                idx = np.concatenate(hits).astype(int) if len(hits) > 1 else hits[0]
                if not len(idx):
                    continue
                q = pts[idx]
                q = q[np.linalg.norm(q - tcp, axis=1) > allow]
                if not len(q):
                    continue
                dist = float(_sdf(s, (q - o_s) @ r_s).min())
                if dist < d and (best is None or dist < best[0]):
                    best = (dist, k, -1)
            if best is not None:
                out[name] = best
        return out

    def link_name(self, name: str, a: int, b: int) -> str:
        """How a closest approach is named: the link, or both links for the arm itself."""
        return f"{self.names[a]} / {self.names[b]}" if name == SELF else self.names[a]

    def samples_to_check(self, q_rad: np.ndarray, stride: int = 10) -> np.ndarray:
        """Indices of a joint path whose configurations are at most ``step_mm`` of link motion
        apart (first and last included). A link moves at most its origin's displacement plus
        its rotation angle times its reach from the origin; that is measured every ``stride``
        samples, and the path taken as evenly fast in between."""
        q = check_array(q_rad, "q_rad", (None, self.arm.dof), min_rows=1)
        n = len(q)
        if n == 1:
            return np.zeros(1, int)
        coarse = np.unique(np.append(np.arange(0, n, stride), n - 1))
        pos, rot = [], []
        for k in coarse:
            self.arm.set_joints(q[k])
            p, r = self._link_frames()
            pos.append(p)
            rot.append(r)
        pos_a, rot_a = np.array(pos), np.array(rot)
        move = np.linalg.norm(np.diff(pos_a, axis=0), axis=2)
        cos = (np.einsum("klji,klji->kl", rot_a[1:], rot_a[:-1]) - 1) / 2
        move = move + np.arccos(np.clip(cos, -1, 1)) * self.extent
        travel = np.concatenate([[0.0], np.cumsum(move.max(axis=1))])  # mm, at the coarse samples
        marks = np.arange(0.0, travel[-1], self.settings.step_mm)
        # the sample at or before each mark: no two checks more than step_mm of travel apart
        at = np.floor(np.interp(marks, travel, coarse)).astype(int)
        return np.unique(np.append(at, n - 1))


def check_path(scene: Clearances, q_rad) -> Clearance:
    """Check a joint path for collisions before it is executed.

    Args:
        scene: the arm and what it must keep clear of.
        q_rad: (N, dof) the joint path (e.g. :attr:`cell.ik.JointTrajectory.q_rad`).

    Returns:
        Clearance: the smallest distance to each obstacle and to the arm itself, with where.

    Raises:
        CollisionError: a link penetrates an obstacle or another link at a checked sample (the
            first such sample, its deepest pair): ``index``, ``link``, ``body``,
            ``distance_mm``.
        InputError: a path that is not (N, dof).
    """
    arm = scene.arm
    q = check_array(q_rad, "q_rad", (None, arm.dof), min_rows=1)
    names = [*scene.bodies, *scene.parts, SELF]
    best: dict[str, tuple[float, str, int] | None] = dict.fromkeys(names)
    q_now = arm.joints()
    try:
        samples = scene.samples_to_check(q)
        for k in samples.tolist():
            found = scene.at(q[k])
            for name, (dist, a, b) in found.items():
                current = best[name]
                if current is None or dist < current[0]:
                    best[name] = (dist, scene.link_name(name, a, b), k)
            hits = {n: v for n, v in found.items() if v[0] < 0}
            if hits:
                name = min(hits, key=lambda n: hits[n][0])
                dist, a, b = hits[name]
                what = (f"link {scene.names[a]} collides with link {scene.names[b]} of the arm"
                        if name == SELF else f"link {scene.names[a]} collides with the {name}")
                raise CollisionError(f"sample {k}: {what} ({-dist:.1f} mm deep)", index=k,
                                     link=scene.link_name(name, a, b), body=name,
                                     distance_mm=dist)
    finally:
        arm.set_joints(q_now)
    result = Clearance({n: (None if v is None else v[0]) for n, v in best.items()},
                       {n: (None if v is None else v[1]) for n, v in best.items()},
                       {n: (None if v is None else v[2]) for n, v in best.items()},
                       samples, scene.settings.warn_clearance_mm)
    logger.info("collision check: %d of %d samples, smallest clearance %s", len(samples), len(q),
                {n: (None if v is None else round(v, 2)) for n, v in result.min_mm.items()})
    return result

