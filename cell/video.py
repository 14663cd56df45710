"""A short video of a cycle, rendered headless: ``cycle.mp4`` (or ``cycle.gif``) for a slide.

The cycle's own world is replayed frame by frame: the arm set to the executed joint trajectory,
the sole where the belt had it (a tracked sole rides on), and the glue drawn where and when each
droplet landed. A camera across the belt from the arm looks down at the sole from afar (a
narrow field of view) and rides along with it, framing it whatever the mode. Frames come from
PyBullet's TinyRenderer (:meth:`cell.world.World.camera_image`: CPU only, no display) and are
encoded by imageio (its ffmpeg plugin for MP4; GIF with imageio alone): the optional extra
``video``.

The droplets landed between two frames become one small mesh body (an octahedron per droplet,
in the sole's frame, posed with the sole): a few hundred bodies for a whole cycle, where a
sphere body per droplet would be thousands to create, move and remove.
"""

from __future__ import annotations

import logging
import math
import os
from pathlib import Path

import numpy as np

from .errors import InputError

__all__ = ["VIDEO_FORMATS", "GLUE_RGBA", "check_video", "write_cycle_video"]

logger = logging.getLogger(__name__)

VIDEO_FORMATS = ("mp4", "gif")
GLUE_RGBA = (1.0, 0.12, 0.78, 1.0)
"""The glue's colour in the video (magenta: no other body of the cell comes near it)."""
FOV_DEG = 15.0
"""The camera's vertical field of view: from afar, the tool above the sole looms less."""
MAX_DROPLETS = 4000
"""Droplets drawn at most (every k-th): 0.2 mm apart on a 700 mm path, denser than they show."""

# an octahedron: 6 corners on the axes, 8 faces counter-clockwise seen from outside
_CORNERS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]], float)
_FACES = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4],
                   [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])


def check_video(fmt: str) -> None:
    """Refuse a format that cannot be written here, before anything runs.

    Raises:
        InputError: unknown format, or imageio (or its ffmpeg plugin for MP4) missing.
    """
    if fmt not in VIDEO_FORMATS:
        raise InputError(f"video format must be one of {', '.join(VIDEO_FORMATS)}, got {fmt!r}")
    try:
        import imageio  # noqa: F401
        if fmt == "mp4":
            import imageio_ffmpeg  # noqa: F401
    except ImportError:
        raise InputError("a video needs imageio with its ffmpeg plugin: pip install "
                         "'solecell[video]' (or imageio[ffmpeg])") from None


def _glyphs(points_mm: np.ndarray, radius_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """One octahedron of ``radius_mm`` at each of ``points_mm`` (K, 3): ((6K, 3) vertices in
    mm, (8K, 3) faces)."""
    v = (points_mm[:, None, :] + radius_mm * _CORNERS[None]).reshape(-1, 3)
    f = (_FACES[None] + 6 * np.arange(len(points_mm))[:, None, None]).reshape(-1, 3)
    return v, f


def _camera(extent_mm: np.ndarray, size_px: tuple[int, int], fov_deg: float) -> np.ndarray:
    """The eye's offset from the sole's centre in [mm], world frame: across the belt from the
    arm (+y) and a little downstream, 35 deg above the belt, far enough that the sole's length
    fills 75 % of the picture's width. From there the tool over the sole's near side hides the
    least of the bead (the wrist shows above the sole, not over it)."""
    half_w = math.atan(math.tan(math.radians(fov_deg) / 2) * size_px[0] / size_px[1])
    dist = 0.5 * float(extent_mm[0]) / 0.75 / math.tan(half_w)
    el, az = math.radians(35.0), math.radians(75.0)  # azimuth from +x
    return dist * np.array([math.cos(el) * math.cos(az), math.cos(el) * math.sin(az),
                            math.sin(el)])


def write_cycle_video(world, res, path: str | os.PathLike, *, fps: float = 15.0,
                      size_px: tuple[int, int] = (640, 400), max_frames: int = 240,
                      hold_s: float = 1.0) -> Path:
    """Render a finished cycle (``res`` from :func:`cell.cellrun.simulate`, its ``world`` still
    open) into a video file; the arm and sole are left where the last frame had them.

    Args:
        world: the world the cycle ran in.
        res: the :class:`cell.cellrun.CellResult`.
        path: ``*.mp4`` or ``*.gif``.
        fps: frames per second of cycle time (played at that rate: real time).
        size_px: (width, height); MP4 wants both even (rounded up).
        max_frames: at most this many rendered frames (the rate drops for long cycles).
        hold_s: the last frame (the whole bead) is shown this long more, in [s].

    Returns:
        the path written.
    """
    import imageio.v3 as iio

    from .io import atomic_path

    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    check_video(fmt)
    w, h = (int(v) + int(v) % 2 for v in size_px)
    fov = FOV_DEG
    t_s, q_rad = res.joints.t_s, res.joints.q_rad
    n = int(min(max_frames, max(2, np.ceil((t_s[-1] - t_s[0]) * fps) + 1)))
    times = np.linspace(float(t_s[0]), float(t_s[-1]), n)
    q = np.column_stack([np.interp(times, t_s, q_rad[:, j]) for j in range(q_rad.shape[1])])
    pose = res.pose
    station = res.settings.layout.station_x_mm - pose.x_mm  # the encoder at the station
    motion = res.belt_motion
    enc = np.interp(times, motion.t_s, motion.true_mm) if motion is not None else np.full(n, station)
    dep = res.deposit
    keep = slice(None, None, max(1, math.ceil(dep.landed_count / MAX_DROPLETS)))
    drops, land = dep.points_body_mm[keep], dep.land_times_s[keep]  # sole frame, when landed
    radius = 0.5 * (res.bead.width_stats.get("mean", 3.0) if res.bead.coverage > 0 else 3.0)
    centre = np.array([0.0, 0.0, 0.5 * float(res.sole.extent_mm[2])])  # sole frame
    eye = _camera(res.sole.extent_mm, (w, h), fov)
    quat = pose.quaternion_xyzw
    frames, chunks, shown = [], [], 0
    order = np.argsort(land, kind="stable")
    drops, land = drops[order], land[order]
    try:
        for i, t in enumerate(times):
            res.arm.set_joints(q[i])
            at = pose.translation_mm + [enc[i], 0.0, 0.0]
            world.set_pose(res.sole_body, at, quat)
            upto = int(np.searchsorted(land, t, side="right"))
            if upto > shown:
                chunks.append(world.add_mesh(*_glyphs(drops[shown:upto], radius), at, quat,
                                             rgba=GLUE_RGBA))
                shown = upto
            if motion is not None:  # landed glue rides on with the sole
                for body in chunks:
                    world.set_pose(body, at, quat)
            target = at + centre
            frames.append(world.camera_image(target + eye, target, (w, h), fov_deg=fov))
    finally:
        for body in chunks:
            world.remove(body)
    frames += [frames[-1]] * int(round(hold_s * fps))
    with atomic_path(path) as tmp:
        tmp = Path(tmp)
        if fmt == "gif":
            iio.imwrite(tmp, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
        else:
            iio.imwrite(tmp, np.stack(frames), extension=".mp4", fps=fps, codec="libx264",
                        macro_block_size=1)
        if tmp.stat().st_size == 0:
            raise InputError(f"{path}: the encoder wrote nothing")
    logger.info("video: %d frames (%dx%d), %d droplets drawn -> %s", len(frames), w, h,
                len(drops), path)
    return path
