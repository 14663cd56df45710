"""A 3-D replay of a cell cycle: one self-contained ``replay.html`` that works offline.

:class:`ReplayScene` holds what the replay shows as plain arrays in the world frame (mm, s): the
belt and the robot stand, the sole mesh placed at the station, the scan cloud, the knots, the
planned path with its speed, the arm (URDF, joint trajectory, base pose) and the glue droplets
with their landing times. :func:`write_replay` turns a scene into one HTML file with three.js
r170 inside (vendored in ``cell/_vendor/three``, MIT; why three.js: README, "The 3-D replay").
The arm's link visuals come from its URDF as yourdfpy reads it (boxes, cylinders, spheres and
mesh files, decimated), its link poses from the URDF's forward kinematics at ``fps`` frames per
second (vectorised over the frames; tested against yourdfpy's and PyBullet's FK).
:func:`scene_from_run` builds a scene from a finished run folder.

The page: orbit, pan and zoom with the mouse, play/pause, a time slider, layer switches.
``replay.html#t=end`` opens at the end of the timeline (``#t=2.5`` at 2.5 s) and ``&view=top``
looks straight down on the sole. ``window.replay`` (``ready``, ``duration``, ``time``, ``setTime(t)``,
``project(points)``, ``measureFps(seconds)``) lets a test drive the page.
"""

from __future__ import annotations

import base64
import json
import logging
import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np

from .checks import check_array, check_number, check_points, check_unit_quaternion
from .errors import CellError, InputError, MeshError, RobotModelError
from .io import atomic_path, write_csv
from .profile import MOVABLE

__all__ = ["ReplayScene", "write_replay", "scene_from_run", "arm_frames", "chain_joints",
           "write_droplets_csv", "DROPLET_COLUMNS", "BEAD_RGB"]

logger = logging.getLogger(__name__)

DROPLET_COLUMNS = ("x_mm", "y_mm", "z_mm", "t_s")
"""Columns of a run folder's ``droplets.csv``: landing points (world frame) and times."""

BEAD_RGB = (255, 31, 200)
"""The glue's colour in the replay (unlit, so a screenshot shows exactly this colour)."""

SOLE_MAX_FACES = 150_000
LINK_MAX_FACES = 4_000
PATH_MAX_POINTS = 20_000


def _empty(*shape: int):
    return field(default_factory=lambda: np.empty(shape))


@dataclass(frozen=True, eq=False)
class ReplayScene:
    """What a replay shows; every array in the world frame, mm, and times in [s].

    Attributes:
        belt_centre_mm, belt_size_mm: (3,) the belt's box (axis-aligned; its top is z = 0).
        sole_vertices_mm: (V, 3) the sole mesh placed on the belt at the robot station.
        sole_faces: (F, 3) integer vertex indices of its triangles.
        path_mm: (P, 3) the planned TCP path (the glue path), in time order.
        path_speed_mm_s: (P,) planned speed along it in [mm/s] (the path's colour).
        urdf: the arm's URDF file.
        joint_names: (dof,) the joints ``q_rad`` drives, base to tool.
        t_s: (M,) strictly ascending joint-trajectory times in [s]: the replay's time axis.
        q_rad: (M, dof) joint values in [rad] at ``t_s`` (the executed joint trajectory).
        base_position_mm: (3,) the arm's base link origin.
        base_orientation_xyzw: (4,) its orientation, unit quaternion (x, y, z, w).
        cloud_mm: (K, 3) the scan cloud (:func:`write_replay` keeps every k-th point).
        knots_mm: (n, 3) the knots.
        box_centres_mm, box_sizes_mm: (B, 3) static boxes (the robot stand); sizes > 0.
        box_quats_xyzw: (B, 4) their orientations.
        droplets_mm: (D, 3) where each droplet landed.
        droplet_t_s: (D,) when it landed in [s], on the axis of ``t_s``.
        droplet_radius_mm: drawn radius of a droplet (about half the bead's width).
        title: the page's title.
        belt_t_s, belt_x_mm: (T,) how far along x [mm] the belt has carried the sole, cloud,
            knots, path and droplets at ascending times [s] (the arrays above give them at
            0); empty: they stand still (a stop-and-go cycle).

    Raises:
        InputError: a wrong shape, a non-finite value, a face index out of range, a size <= 0,
            times not ascending, or a quaternion that is not unit.
    """

    belt_centre_mm: np.ndarray
    belt_size_mm: np.ndarray
    sole_vertices_mm: np.ndarray
    sole_faces: np.ndarray
    path_mm: np.ndarray
    path_speed_mm_s: np.ndarray
    urdf: str
    joint_names: tuple[str, ...]
    t_s: np.ndarray
    q_rad: np.ndarray
    base_position_mm: np.ndarray
    base_orientation_xyzw: np.ndarray
    cloud_mm: np.ndarray = _empty(0, 3)
    knots_mm: np.ndarray = _empty(0, 3)
    box_centres_mm: np.ndarray = _empty(0, 3)
    box_sizes_mm: np.ndarray = _empty(0, 3)
    box_quats_xyzw: np.ndarray = _empty(0, 4)
    droplets_mm: np.ndarray = _empty(0, 3)
    droplet_t_s: np.ndarray = _empty(0)
    droplet_radius_mm: float = 1.5
    title: str = "SoleCell replay"
    belt_t_s: np.ndarray = _empty(0)
    belt_x_mm: np.ndarray = _empty(0)

    def __post_init__(self):
        put = object.__setattr__
        put(self, "belt_centre_mm", check_array(self.belt_centre_mm, "belt_centre_mm", (3,)))
        put(self, "belt_size_mm", _sizes(self.belt_size_mm, "belt_size_mm", (3,)))
        v = check_points(self.sole_vertices_mm, "sole_vertices_mm", min_rows=3)
        put(self, "sole_vertices_mm", v)
        put(self, "sole_faces", _faces(self.sole_faces, len(v)))
        path = check_points(self.path_mm, "path_mm", min_rows=2)
        put(self, "path_mm", path)
        put(self, "path_speed_mm_s", check_array(self.path_speed_mm_s, "path_speed_mm_s", (len(path),)))
        put(self, "urdf", os.fspath(self.urdf))
        names = tuple(self.joint_names)
        if not names or not all(isinstance(n, str) for n in names):
            raise InputError(f"joint_names must be one or more strings, got {self.joint_names!r}")
        put(self, "joint_names", names)
        t = _ascending(self.t_s, "t_s", min_rows=1)
        put(self, "t_s", t)
        put(self, "q_rad", check_array(self.q_rad, "q_rad", (len(t), len(names))))
        put(self, "base_position_mm", check_array(self.base_position_mm, "base_position_mm", (3,)))
        put(self, "base_orientation_xyzw", check_unit_quaternion(self.base_orientation_xyzw,
                                                                 "base_orientation_xyzw"))
        put(self, "cloud_mm", check_points(self.cloud_mm, "cloud_mm", min_rows=0))
        put(self, "knots_mm", check_points(self.knots_mm, "knots_mm", min_rows=0))
        centres = check_points(self.box_centres_mm, "box_centres_mm", min_rows=0)
        put(self, "box_centres_mm", centres)
        put(self, "box_sizes_mm", _sizes(self.box_sizes_mm, "box_sizes_mm", (len(centres), 3)))
        quats = check_array(self.box_quats_xyzw, "box_quats_xyzw", (len(centres), 4))
        put(self, "box_quats_xyzw", np.array([check_unit_quaternion(q, f"box_quats_xyzw[{i}]")
                                              for i, q in enumerate(quats)]).reshape(-1, 4))
        drops = check_points(self.droplets_mm, "droplets_mm", min_rows=0)
        put(self, "droplets_mm", drops)
        put(self, "droplet_t_s", check_array(self.droplet_t_s, "droplet_t_s", (len(drops),)))
        put(self, "droplet_radius_mm", check_number(self.droplet_radius_mm, "droplet_radius_mm",
                                                    positive=True))
        put(self, "title", str(self.title))
        bt = _ascending(self.belt_t_s, "belt_t_s", min_rows=0) if len(self.belt_t_s) else \
            np.empty(0)
        put(self, "belt_t_s", bt)
        put(self, "belt_x_mm", check_array(self.belt_x_mm, "belt_x_mm", (len(bt),)))

    @property
    def duration_s(self) -> float:
        """End of the timeline in [s]: the last joint sample or the last landing, if later."""
        last = float(self.t_s[-1])
        return max(last, float(self.droplet_t_s.max())) if len(self.droplet_t_s) else last


def _sizes(a, name: str, shape: tuple) -> np.ndarray:
    arr = check_array(a, name, shape)
    if np.any(arr <= 0):
        raise InputError(f"{name} must be > 0, got {arr.tolist()}")
    return arr


def _faces(f, n_vertices: int) -> np.ndarray:
    arr = np.asarray(f)
    if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0:
        raise InputError(f"Expected sole_faces of shape (F, 3) with F >= 1, got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.integer):
        raise InputError(f"sole_faces must be integer vertex indices, got dtype {arr.dtype}")
    bad = np.flatnonzero(((arr < 0) | (arr >= n_vertices)).any(axis=1))
    if len(bad):
        raise InputError(f"sole_faces[{bad[0]}] = {arr[bad[0]].tolist()} indexes outside the "
                         f"{n_vertices} vertices")
    return arr.astype(np.int64)


def _ascending(a, name: str, min_rows: int) -> np.ndarray:
    t = check_array(a, name, (None,), min_rows=min_rows)
    bad = np.flatnonzero(np.diff(t) <= 0)
    if len(bad):
        raise InputError(f"{name} must be strictly ascending; {name}[{bad[0] + 1}] = "
                         f"{t[bad[0] + 1]:g} follows {t[bad[0]]:g}")
    return t


# -- the arm from its URDF ------------------------------------------------------------------------
def _load_urdf(path: str):
    import yourdfpy

    if not Path(path).is_file():
        raise RobotModelError(f"{path}: no such URDF file")
    try:
        return yourdfpy.URDF.load(path, build_scene_graph=False, load_meshes=False,
                                  build_collision_scene_graph=False, load_collision_meshes=False)
    except Exception as exc:  # yourdfpy raises its own errors and lxml's
        raise RobotModelError(f"{path}: yourdfpy cannot read this URDF ({exc})") from exc


def chain_joints(urdf: str | os.PathLike, tool_link: str) -> tuple[str, ...]:
    """The movable joints from the URDF's root to ``tool_link``, in order (the joint order of
    :func:`cell.arm.load_arm`, i.e. of ``joints.csv``'s ``<name>_rad`` columns).

    Raises:
        RobotModelError: unreadable URDF or no link ``tool_link``.
    """
    from .profile import movable_chain, urdf_tree

    if not Path(urdf).is_file():
        raise RobotModelError(f"{urdf}: no such URDF file")
    try:
        links, parent = urdf_tree(urdf)
    except InputError as exc:
        raise RobotModelError(str(exc)) from None
    if tool_link not in links:
        raise RobotModelError(f"{urdf}: no link named '{tool_link}'; its links are: "
                              + ", ".join(links))
    return movable_chain(parent, tool_link)


def _base_matrix(scene: ReplayScene) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    base = np.eye(4)
    base[:3, :3] = Rotation.from_quat(scene.base_orientation_xyzw).as_matrix()
    base[:3, 3] = scene.base_position_mm
    return base


def _frame_times(scene: ReplayScene, fps: float) -> np.ndarray:
    t0 = float(scene.t_s[0])
    t1 = max(scene.duration_s, t0 + 1.0 / fps)  # one joint sample: a still of one frame's length
    return np.linspace(t0, t1, int(np.ceil((t1 - t0) * fps - 1e-9)) + 1)


def _root(model) -> str:
    children = {j.child for j in model.robot.joints}
    roots = [link.name for link in model.robot.links if link.name not in children]
    if len(roots) != 1:
        raise RobotModelError(f"the URDF has {len(roots)} root links ({', '.join(roots)}), not one")
    return roots[0]


def _fk(model, joint_names: tuple[str, ...], q: np.ndarray) -> dict[str, np.ndarray]:
    """{link: (F, 4, 4) pose in the root link's frame, metres} for F joint vectors ``q``.

    Vectorised over the frames: 200 frames take 0.5-5 ms (arm6, kuka_iiwa, xarm6) where
    yourdfpy's ``update_cfg`` + ``get_transform`` per frame and link took 110-230 ms, a quarter
    of the 1 s budget of a replay, growing with the cycle's length; ``test_replay`` checks it
    against ``get_transform``.
    """
    value = {n: q[:, k] for k, n in enumerate(joint_names)}
    for j in model.robot.joints:  # mimic joints follow their leader
        if j.mimic is not None and j.mimic.joint in value and j.name not in value:
            value[j.name] = j.mimic.multiplier * value[j.mimic.joint] + j.mimic.offset
    children: dict[str, list] = {}
    for j in model.robot.joints:
        children.setdefault(j.parent, []).append(j)
    root = _root(model)
    poses = {root: np.broadcast_to(np.eye(4), (len(q), 4, 4))}
    stack = [root]
    while stack:
        parent = stack.pop()
        for j in children.get(parent, []):
            m = poses[parent] @ (np.eye(4) if j.origin is None else j.origin)
            x = value.get(j.name)
            if x is not None and j.type in MOVABLE:
                axis = np.asarray(j.axis if j.axis is not None else (1.0, 0.0, 0.0), dtype=float)
                axis = axis / np.linalg.norm(axis)
                motion = np.broadcast_to(np.eye(4), (len(q), 4, 4)).copy()
                if j.type == "prismatic":
                    motion[:, :3, 3] = x[:, None] * axis
                else:  # Rodrigues: I + sin K + (1 - cos) K^2
                    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]],
                                  [-axis[1], axis[0], 0.0]])
                    motion[:, :3, :3] += (np.sin(x)[:, None, None] * k
                                          + (1.0 - np.cos(x))[:, None, None] * (k @ k))
                m = m @ motion
            poses[j.child] = m
            stack.append(j.child)
    return poses


def arm_frames(scene: ReplayScene, fps: float = 30.0, links: tuple[str, ...] | None = None,
               *, _model=None) -> tuple[np.ndarray, tuple[str, ...], np.ndarray]:
    """The arm's link poses at evenly spaced frames of the timeline (FK of the URDF).

    Joint values are interpolated linearly between the samples of ``scene.t_s`` (held at the
    ends); joints of the URDF not in ``scene.joint_names`` stay at 0 (mimic joints follow).

    Args:
        scene: the replay scene.
        fps: frames per second (at least 2 frames in all).
        links: the links wanted (default: every link of the URDF).

    Returns:
        (t_s (F,), link names (L,), poses (F, L, 4, 4)): homogeneous link frames, world frame,
        translations in mm; frame spacing <= 1 / fps from ``t_s[0]`` to ``scene.duration_s``.

    Raises:
        RobotModelError: unreadable URDF, or a joint or link name it does not have.
    """
    fps = check_number(fps, "fps", positive=True)
    model = _model or _load_urdf(scene.urdf)
    unknown = [n for n in scene.joint_names if n not in model.joint_map]
    if unknown:
        raise RobotModelError(f"{scene.urdf}: no joint(s) {', '.join(unknown)}")
    links = tuple(model.link_map) if links is None else tuple(links)
    missing = [n for n in links if n not in model.link_map]
    if missing:
        raise RobotModelError(f"{scene.urdf}: no link(s) {', '.join(missing)}")
    times = _frame_times(scene, fps)
    q = np.column_stack([np.interp(times, scene.t_s, scene.q_rad[:, k])
                         for k in range(len(scene.joint_names))])
    fk = _fk(model, scene.joint_names, q)
    poses = np.stack([fk[name] for name in links], axis=1)  # (F, L, 4, 4), metres
    poses = poses * np.array([1.0, 1.0, 1.0, 1000.0])  # translations in mm
    poses[..., 3, 3] = 1.0
    return times, links, _base_matrix(scene) @ poses


def _mesh_file(filename: str, urdf_dir: Path) -> Path:
    """A visual's mesh file as PyBullet finds it: ``package://`` and ``file://`` stripped, then
    relative to the URDF's folder or one of its parents."""
    name = filename
    for prefix in ("package://", "file://"):
        if name.startswith(prefix):
            name = name[len(prefix):]
    if Path(name).is_absolute() and Path(name).is_file():
        return Path(name)
    for d in (urdf_dir, *urdf_dir.parents):
        if (d / name).is_file():
            return d / name
    raise RobotModelError(f"{urdf_dir}: mesh file {filename} not found")


def _decimate(v: np.ndarray, f: np.ndarray, max_faces: int) -> tuple[np.ndarray, np.ndarray]:
    """At most ``max_faces`` triangles, by open3d's vertex clustering on a growing grid.

    Not quadric decimation: on a non-manifold mesh it stalls (xarm6's link2: 26 118 -> 8 542
    triangles for a target of 4 000, in 1.5 s); clustering gets there in 0.1 s.
    """
    if len(f) <= max_faces:
        return v, f
    import open3d as o3d

    mesh = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(v), o3d.utility.Vector3iVector(f))
    voxel = max(float(np.linalg.norm(v.max(axis=0) - v.min(axis=0))) / 500.0, 1e-9)
    while True:
        out = mesh.simplify_vertex_clustering(voxel_size=voxel)
        if len(out.triangles) <= max_faces:
            return np.asarray(out.vertices), np.asarray(out.triangles)
        voxel *= 1.25


def _link_visuals(model, urdf: str) -> list[tuple[str, list[tuple[tuple, np.ndarray, np.ndarray]]]]:
    """[(link name, [(rgba, (V, 3) vertices in the link frame in mm, (F, 3) faces), ...]), ...]
    for the links that have visuals; one part per colour."""
    import trimesh

    named = {m.name: m.color.rgba for m in model.robot.materials if m.color is not None}
    out = []
    for link in model.robot.links:
        parts: dict[tuple, list] = {}
        for vis in link.visuals:
            g = vis.geometry
            if g.box is not None:
                mesh = trimesh.creation.box(extents=g.box.size)
            elif g.cylinder is not None:
                mesh = trimesh.creation.cylinder(radius=g.cylinder.radius, height=g.cylinder.length,
                                                 sections=24)
            elif g.sphere is not None:
                mesh = trimesh.creation.icosphere(subdivisions=2, radius=g.sphere.radius)
            elif g.mesh is not None:
                path = _mesh_file(g.mesh.filename, Path(urdf).parent)
                try:
                    mesh = trimesh.load_mesh(path)
                except Exception as exc:  # trimesh raises many types for unreadable files
                    raise RobotModelError(f"{path}: trimesh cannot read this mesh ({exc})") from exc
                if g.mesh.scale is not None:
                    mesh.apply_scale(g.mesh.scale)
                v, f = _decimate(np.asarray(mesh.vertices), np.asarray(mesh.faces), LINK_MAX_FACES)
                mesh = trimesh.Trimesh(v, f, process=False)
            else:
                continue
            if vis.origin is not None:
                mesh.apply_transform(vis.origin)
            mat = vis.material
            if mat is not None and mat.color is not None:
                rgba = mat.color.rgba
            else:  # a named material of the robot, or grey
                rgba = named.get(mat.name if mat is not None else None, (0.6, 0.6, 0.6, 1.0))
            parts.setdefault(tuple(float(c) for c in rgba), []).append(mesh)
        merged = []
        for rgba, meshes in parts.items():
            first = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
            merged.append((rgba, 1000.0 * np.vstack([m.vertices for m in meshes]),
                           np.vstack([m.faces + k for m, k in zip(meshes, first, strict=True)])))
        if merged:
            out.append((link.name, merged))
    return out


# -- the page --------------------------------------------------------------------------------------
def _b64(a, dtype: str) -> str:
    """Little-endian bytes of ``a`` as ``dtype`` (``<f4``, ``<u4``), base64."""
    return base64.b64encode(np.ascontiguousarray(a, dtype=dtype).tobytes()).decode("ascii")


def _every_kth(a: np.ndarray, max_rows: int, keep_last: bool = False) -> np.ndarray:
    """At most ``max_rows`` rows: every k-th (deterministic, and even over a scan's profiles)."""
    if len(a) <= max_rows:
        return a
    k = int(np.ceil(len(a) / max_rows))
    idx = np.arange(0, len(a), k)
    if keep_last and idx[-1] != len(a) - 1:
        idx = np.append(idx[:-1], len(a) - 1)
    return a[idx]


def _payload(scene: ReplayScene, fps: float, max_cloud_points: int) -> dict:
    model = _load_urdf(scene.urdf)
    visuals = _link_visuals(model, scene.urdf)
    times, _, poses = arm_frames(scene, fps, tuple(name for name, _ in visuals), _model=model)
    from scipy.spatial.transform import Rotation

    quat = Rotation.from_matrix(poses[..., :3, :3].reshape(-1, 3, 3)).as_quat().reshape(
        len(times), len(visuals), 4)
    pose7 = np.concatenate([poses[..., :3, 3], quat], axis=2)  # (F, L, 7): x, y, z, qx, qy, qz, qw
    v, f = _decimate(scene.sole_vertices_mm, scene.sole_faces, SOLE_MAX_FACES)
    keep = np.arange(len(scene.path_mm))
    keep = _every_kth(keep, PATH_MAX_POINTS, keep_last=True)
    order = np.argsort(scene.droplet_t_s, kind="stable")
    speed = scene.path_speed_mm_s
    lo, hi = scene.sole_vertices_mm.min(axis=0), scene.sole_vertices_mm.max(axis=0)
    return {
        "title": scene.title,
        "t0_s": float(times[0]), "duration_s": float(times[-1]),
        "frame_dt_s": float(times[1] - times[0]), "frames": len(times),
        "focus": {"centre": ((lo + hi) / 2).tolist(), "extent": (hi - lo).tolist()},
        "belt": {"centre": scene.belt_centre_mm.tolist(), "size": scene.belt_size_mm.tolist()},
        "boxes": [{"centre": c.tolist(), "size": s.tolist(), "quat": q.tolist()} for c, s, q in
                  zip(scene.box_centres_mm, scene.box_sizes_mm, scene.box_quats_xyzw, strict=True)],
        "sole": {"v": _b64(v, "<f4"), "f": _b64(f, "<u4")},
        "cloud": _b64(_every_kth(scene.cloud_mm, max_cloud_points), "<f4"),
        "knots": _b64(scene.knots_mm, "<f4"),
        "path": {"p": _b64(scene.path_mm[keep], "<f4"), "speed": _b64(speed[keep], "<f4"),
                 "range": [float(speed.min()), float(max(speed.max(), speed.min() + 1e-6))]},
        "arm": {"links": [{"name": name, "parts": [{"rgba": list(rgba), "v": _b64(pv, "<f4"),
                                                    "f": _b64(pf, "<u4")} for rgba, pv, pf in parts]}
                          for name, parts in visuals],
                "poses": _b64(pose7, "<f4"), "base": scene.base_position_mm.tolist()},
        "droplets": {"p": _b64(scene.droplets_mm[order], "<f4"),
                     "t": _b64(scene.droplet_t_s[order], "<f4"),
                     "radius_mm": scene.droplet_radius_mm, "rgb": list(BEAD_RGB)},
        "belt_motion": ({"t": _b64(scene.belt_t_s, "<f4"), "x": _b64(scene.belt_x_mm, "<f4")}
                        if len(scene.belt_t_s) else None),
    }


def _asset(*parts: str) -> str:
    return resources.files("cell").joinpath("/".join(parts)).read_text(encoding="utf-8")


def _data_url(js: str) -> str:
    return "data:text/javascript;base64," + base64.b64encode(js.encode("utf-8")).decode("ascii")


def write_replay(path: str | os.PathLike, scene: ReplayScene, *, force: bool = False,
                 fps: float = 30.0, max_cloud_points: int = 100_000) -> Path:
    """Write ``scene`` as one self-contained HTML file (three.js inside; no network needed).

    Arrays go in as base64 float32; the sole keeps at most 150 000 triangles, each mesh file of
    the arm 4 000, the path 20 000 points and the cloud ``max_cloud_points`` (every k-th point).
    The same scene gives byte-identical files.

    Args:
        path: the HTML file (e.g. ``RUN_DIR/replay.html``).
        scene: what to show.
        force: overwrite an existing file.
        fps: frames per second of the arm's animation (joint values interpolated between).
        max_cloud_points: most scan points kept.

    Returns:
        ``path``, written atomically (no partial file under that name, ever).

    Raises:
        OutputExistsError: ``path`` exists and ``force`` is false.
        RobotModelError: the URDF or one of its mesh files cannot be read.
        InputError: a bad ``fps`` or ``max_cloud_points``.
    """
    from .io import check_writable

    if not isinstance(scene, ReplayScene):
        raise InputError(f"scene must be a ReplayScene, got {type(scene).__name__}")
    if isinstance(max_cloud_points, bool) or not isinstance(max_cloud_points, int) or max_cloud_points < 0:
        raise InputError(f"max_cloud_points must be an integer >= 0, got {max_cloud_points!r}")
    check_writable(path, force)
    data = json.dumps(_payload(scene, fps, max_cloud_points), separators=(",", ":"))
    title = scene.title.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")
    page = (_asset("replay_page.html")
            .replace("__TITLE__", title)
            .replace("__THREE__", _data_url(_asset("_vendor", "three", "three.module.min.js")))
            .replace("__ORBIT__", _data_url(_asset("_vendor", "three", "OrbitControls.js")))
            .replace("__DATA__", data.replace("</", "<\\/")))  # data never closes its <script>
    raw = page.encode("utf-8")
    with atomic_path(path, force) as tmp:
        tmp.write_bytes(raw)
        if tmp.stat().st_size != len(raw):
            raise CellError(f"{path}: short write ({tmp.stat().st_size} of {len(raw)} bytes)")
    logger.info("wrote %s (%.1f MB)", path, len(raw) / 1e6)
    return Path(path)


# -- from a run folder ----------------------------------------------------------------------------
def write_droplets_csv(path: str | os.PathLike, points_mm, land_t_s, *, force: bool = False) -> Path:
    """Write a run folder's ``droplets.csv``: landing points (D, 3) mm, world frame, and landing
    times (D,) in [s] on the joint trajectory's time axis (a ``Deposit``'s ``points_mm`` and
    ``land_times_s``)."""
    p = check_points(points_mm, "points_mm", min_rows=0)
    t = check_array(land_t_s, "land_t_s", (len(p),))
    return write_csv(path, DROPLET_COLUMNS, np.column_stack([p, t]), force=force, fmt="%.6f")


def scene_from_run(run_dir: str | os.PathLike) -> ReplayScene:
    """A replay scene from a finished run folder (:func:`cell.cellrun.run_cell`'s files).

    Reads ``settings.json`` and ``summary.json`` (the layout, the sole's pose, the arm),
    ``sole.stl`` (sole frame), ``cloud.ply`` and ``knots.csv`` (belt frame), ``trajectory.csv``
    (world frame), ``joints.csv``, and ``droplets.csv`` when there is one (run folders do not
    hold the droplets yet: without it the replay shows no glue). Belt-frame data are carried to
    the world at the station as the cell did: belt + (station_x - pose x, 0, 0).

    Raises:
        InputError: a missing or unreadable file, or joints.csv not matching the URDF's chain.
    """
    import trimesh

    from .arm import DEFAULT_URDF
    from .cellrun import RunSettings
    from .conveyor import Conveyor, SolePose
    from .io import read_csv, read_point_cloud
    from .knots import read_knots_csv
    from .world import World

    run = Path(run_dir)
    if not run.is_dir():
        raise InputError(f"{run}: no such run folder")
    for name in ("settings.json", "summary.json", "trajectory.csv", "joints.csv", "knots.csv",
                 "cloud.ply"):
        if not (run / name).is_file():
            raise InputError(f"{run}: no {name}; is this a finished run folder?")
    settings = RunSettings.from_json(run / "settings.json")
    try:
        pose = SolePose(**json.loads((run / "summary.json").read_text())["stages"]["sole"]["pose"])
    except (ValueError, KeyError, TypeError) as exc:
        raise InputError(f"{run / 'summary.json'}: no sole pose ({exc})") from None
    shift = np.array([settings.layout.station_x_mm - pose.x_mm, 0.0, 0.0])  # belt -> world

    mesh_path = next((run / n for n in ("sole.stl", "sole.ply") if (run / n).is_file()), None)
    if mesh_path is None:
        raise InputError(f"{run}: no sole.stl or sole.ply")
    try:
        mesh = trimesh.load_mesh(mesh_path)
    except Exception as exc:  # trimesh raises many types for unreadable files
        raise MeshError(f"{mesh_path}: cannot read the sole mesh ({exc})", str(mesh_path)) from None

    traj = read_csv(run / "trajectory.csv", ("t_s", "x_mm", "y_mm", "z_mm", "vx_mm_s", "vy_mm_s",
                                             "vz_mm_s"))
    urdf = settings.robot.urdf or str(DEFAULT_URDF)
    names = chain_joints(urdf, settings.robot.tool_link)
    q_cols = tuple(f"{name}_rad" for name in names)
    joints = read_csv(run / "joints.csv", ("t_s",))
    if q_cols[0] not in joints and "q1_rad" in joints:  # a run folder from before joint names
        q_cols = tuple(f"q{k + 1}_rad" for k in range(len(names)))
    joints = read_csv(run / "joints.csv", ("t_s", *q_cols))
    others = [c for c in joints if c.endswith("_rad") and c not in q_cols]
    if others:
        raise InputError(f"{run / 'joints.csv'}: joint column(s) {', '.join(others)} are not on "
                         f"the chain of {urdf} up to '{settings.robot.tool_link}'")
    drops = np.empty((0, 4))
    if (run / "droplets.csv").is_file():
        d = read_csv(run / "droplets.csv", DROPLET_COLUMNS)
        drops = np.column_stack([d[c] for c in DROPLET_COLUMNS])
    with World() as world:  # the belt's box, read from its URDF as the cell does
        belt = Conveyor(world, settings.conveyor)
        lo, hi = belt.belt_lo, belt.belt_hi
    lay = settings.layout
    stand = np.asarray(lay.stand_size_mm, dtype=float)
    width = _bead_width(run)
    return ReplayScene(
        belt_centre_mm=(lo + hi) / 2, belt_size_mm=hi - lo,
        sole_vertices_mm=pose.to_belt(np.asarray(mesh.vertices)) + shift,
        sole_faces=np.asarray(mesh.faces),
        path_mm=np.column_stack([traj["x_mm"], traj["y_mm"], traj["z_mm"]]),
        path_speed_mm_s=np.linalg.norm(np.column_stack([traj["vx_mm_s"], traj["vy_mm_s"],
                                                        traj["vz_mm_s"]]), axis=1),
        urdf=urdf, joint_names=names, t_s=joints["t_s"],
        q_rad=np.column_stack([joints[c] for c in q_cols]),
        base_position_mm=np.asarray(lay.base_position_mm),
        base_orientation_xyzw=np.asarray(lay.base_orientation_xyzw),
        cloud_mm=read_point_cloud(run / "cloud.ply") + shift,
        knots_mm=read_knots_csv(run / "knots.csv").positions + shift,
        box_centres_mm=np.asarray([lay.base_position_mm]) - [0.0, 0.0, stand[2] / 2],
        box_sizes_mm=stand[None], box_quats_xyzw=np.asarray([lay.base_orientation_xyzw]),
        droplets_mm=drops[:, :3], droplet_t_s=drops[:, 3],
        droplet_radius_mm=width / 2 if width else 1.5,
        title=f"SoleCell replay: {run.resolve().name}")


def _bead_width(run: Path) -> float | None:
    """The measured mean bead width in mm from ``bead.json``, if there is one."""
    try:
        w = json.loads((run / "bead.json").read_text())["width_mm"]["mean"]
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return float(w) if isinstance(w, (int, float)) and np.isfinite(w) and w > 0 else None
