"""A short video of a cycle, rendered headless: ``cycle.mp4`` (or ``cycle.gif``) for a slide.

The cycle's own world is replayed frame by frame: the arm set to the executed joint trajectory,
the sole where the belt had it (a tracked sole rides on), and each droplet appearing as a small
sphere where it landed on the sole, once it has landed. Frames come from PyBullet's TinyRenderer
(:meth:`cell.world.World.camera_image`: CPU only, no display) and are encoded by imageio (its
ffmpeg plugin for MP4; GIF with imageio alone): the optional extra ``video``.
"""

from __future__ import annotations

import logging
import os
from pathlib import Path

import numpy as np

from .errors import InputError

__all__ = ["VIDEO_FORMATS", "check_video", "write_cycle_video"]

logger = logging.getLogger(__name__)

VIDEO_FORMATS = ("mp4", "gif")
MAX_DROPLETS = 1500
"""Droplets drawn at most (every k-th): TinyRenderer's time grows with the bodies it draws."""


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


def write_cycle_video(world, res, path: str | os.PathLike, *, fps: float = 15.0,
                      size_px: tuple[int, int] = (640, 400), max_frames: int = 240) -> Path:
    """Render a finished cycle (``res`` from :func:`cell.cellrun.simulate`, its ``world`` still
    open) into a video file; the arm and sole are left where the last frame had them.

    Args:
        world: the world the cycle ran in.
        res: the :class:`cell.cellrun.CellResult`.
        path: ``*.mp4`` or ``*.gif``.
        fps: frames per second of cycle time (played at that rate: real time).
        size_px: (width, height); MP4 wants both even (rounded up).
        max_frames: at most this many frames (the rate drops for long cycles).

    Returns:
        the path written.
    """
    import imageio.v3 as iio

    from .io import atomic_path

    path = Path(path)
    fmt = path.suffix.lstrip(".").lower()
    check_video(fmt)
    w, h = (int(v) + int(v) % 2 for v in size_px)
    t_end = float(res.joints.t_s[-1])
    n = int(min(max_frames, max(2, np.ceil(t_end * fps) + 1)))
    times = np.linspace(float(res.joints.t_s[0]), t_end, n)
    q = np.column_stack([np.interp(times, res.joints.t_s, res.joints.q_rad[:, j])
                         for j in range(res.joints.q_rad.shape[1])])
    pose = res.pose
    station = res.settings.layout.station_x_mm - pose.x_mm  # the encoder at the station
    enc = (np.interp(times, res.belt_motion.t_s, res.belt_motion.true_mm)
           if res.belt_motion is not None else np.full(n, station))
    dep = res.deposit
    keep = np.arange(0, dep.landed_count, max(1, int(np.ceil(dep.landed_count / MAX_DROPLETS))))
    drops_belt = pose.to_belt(dep.points_body_mm[keep])  # where each landed, belt frame
    land = dep.land_times_s[keep]
    radius = 0.5 * (res.bead.width_stats.get("mean", 3.0) if res.bead.coverage > 0 else 3.0)
    target = np.array([pose.x_mm + 0.5 * (enc.min() + enc.max()), 0.0, 40.0])  # the sole's sweep
    eye = target + [-250.0, 900.0, 550.0]  # across the belt from the arm, looking down at it
    frames, shown = [], np.zeros(len(land), bool)
    markers: list[int] = []
    marker_belt = np.empty((0, 3))
    for i, t in enumerate(times):
        res.arm.set_joints(q[i])
        world.set_pose(res.sole_body, pose.translation_mm + [enc[i], 0.0, 0.0],
                       pose.quaternion_xyzw)
        new = (~shown) & (land <= t)
        if new.any():
            markers += world.add_spheres(drops_belt[new] + [enc[i], 0.0, 0.0], radius)
            marker_belt = np.vstack([marker_belt, drops_belt[new]])
            shown |= new
        if res.belt_motion is not None and markers:  # landed glue rides on with the sole
            for body, p in zip(markers, marker_belt, strict=True):
                world.set_pose(body, p + [enc[i], 0.0, 0.0])
        frames.append(world.camera_image(eye, target, (w, h)))
    for body in markers:
        world.remove(body)
    with atomic_path(path) as tmp:
        tmp = Path(tmp)
        if fmt == "gif":
            iio.imwrite(tmp, np.stack(frames), extension=".gif", duration=1000.0 / fps, loop=0)
        else:
            iio.imwrite(tmp, np.stack(frames), extension=".mp4", fps=fps, codec="libx264",
                        macro_block_size=1)
        if tmp.stat().st_size == 0:
            raise InputError(f"{path}: the encoder wrote nothing")
    logger.info("video: %d frames (%dx%d) -> %s", n, w, h, path)
    return path
