"""Nozzle (TCP) frames along a trajectory: from the knots' surface frames to tool rotations.

Pipeline::

    knot normals + tangents --knot_frames--> one nozzle frame per knot (n, 3, 3)
    knot frames + arc length of each knot --nozzle_frames--> NozzleFrames: R(s), C2 in s
    path + NozzleFrames + stand-off --tcp_along--> TCP targets (N, 3) mm and rotations (N, 3, 3)

The nozzle's rotation is a C2 function of the arc length s along the path (a rotation spline
through the knot frames, after smoothing the knot normals along the loop), so the wrist has
no acceleration spike at a knot (slerping knot to knot made the angular velocity jump at every
knot: 77-895 rad/s^2 on the joints of the default cycle). Keyed by arc length rather than the
spline parameter, the nozzle turns only while the TCP moves (at rest where the path rests).
:func:`tool_rotations` keeps the per-sample knot-to-knot slerp for callers that have samples
only.

Frames are whatever frame the normals are given in (the sole frame, or the world frame once
carried there by :meth:`cell.station.CellLayout.sole_to_world`); lengths in mm.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .checks import check_array, check_number, check_points, check_rotations
from .errors import InputError

__all__ = ["nozzle_down", "knot_frames", "smooth_along", "NozzleFrames", "nozzle_frames",
           "path_arc_length", "tcp_along", "tool_rotations", "offset_along_tool"]


def nozzle_down(n: int) -> np.ndarray:
    """(n, 3, 3) TCP rotations with the nozzle straight down (z = -z_world, x = +x_world)."""
    return np.broadcast_to(np.diag([1.0, -1.0, -1.0]), (n, 3, 3)).copy()


def knot_frames(normals, tangents, *, tilt_deg: float = 0.0, lead_deg: float = 0.0,
                reference=(1.0, 0.0, 0.0)) -> np.ndarray:
    """One nozzle frame per knot: z into the surface, tilted and led, x along ``reference``.

    Per knot: ``z = -normal`` (the nozzle points into the surface), then turned by ``tilt_deg``
    about the tangent so that z leans toward the inward direction (``normal x tangent``, the
    inside of a counter-clockwise loop): the tip aims inward, the valve body leans outward over
    the rim; then by ``lead_deg`` toward the tangent (positive: the tip aims ahead along the
    travel direction, a push angle; negative: lag). The spin about the nozzle axis does not matter
    to a round nozzle, so x is ``reference`` made orthogonal to z: that keeps the wrist from
    winding up a full turn around a closed loop.

    Args:
        normals: (n, 3) surface normals at the knots (outward, i.e. up on a sole's top).
        tangents: (n, 3) travel directions at the knots.
        tilt_deg: tilt toward the inward direction, degrees.
        lead_deg: lead (+) / lag (-) angle along the tangent, degrees.
        reference: (3,) direction that x follows, same frame as the normals.

    Returns:
        (n, 3, 3) rotation matrices (columns x, y, z of the TCP frame), frame of the normals.
    """
    from scipy.spatial.transform import Rotation

    nrm = check_points(normals, "normals")
    tan = check_points(tangents, "tangents")
    if tan.shape != nrm.shape:
        raise InputError(f"normals {nrm.shape} and tangents {tan.shape} differ in shape")
    for name, v in (("tilt_deg", tilt_deg), ("lead_deg", lead_deg)):
        if not (math.isfinite(v) and abs(v) < 90):
            raise InputError(f"{name} must be finite and within +-90 degrees, got {v}")
    nl = np.linalg.norm(nrm, axis=1)
    if np.any(nl < 1e-9):
        raise InputError(f"normal {int(np.argmin(nl))} has zero length")
    nrm = nrm / nl[:, None]
    tan = tan - np.sum(tan * nrm, axis=1, keepdims=True) * nrm
    tl = np.linalg.norm(tan, axis=1)
    if np.any(tl < 1e-9):
        raise InputError(f"tangent {int(np.argmin(tl))} is zero or parallel to its normal")
    tan /= tl[:, None]
    inward = np.cross(nrm, tan)
    turn = (Rotation.from_rotvec(-inward * math.radians(lead_deg))
            * Rotation.from_rotvec(tan * math.radians(tilt_deg)))
    z = turn.apply(-nrm)
    ref = np.broadcast_to(np.asarray(reference, dtype=float), z.shape)
    x = ref - np.sum(ref * z, axis=1, keepdims=True) * z
    xl = np.linalg.norm(x, axis=1)
    weak = xl < 1e-6  # z parallel to the reference: fall back on the tangent
    x[weak] = tan[weak] - np.sum(tan[weak] * z[weak], axis=1, keepdims=True) * z[weak]
    x /= np.linalg.norm(x, axis=1, keepdims=True)
    return np.stack([x, np.cross(z, x), z], axis=2)


def smooth_along(vectors, s_mm, sigma_mm: float, *, loop_mm: float | None = None) -> np.ndarray:
    """Unit vectors averaged along a path with a Gaussian of ``sigma_mm`` in arc length.

    Knot normals come from a scanned cloud and scatter by about a degree from knot to knot;
    splined as they are, that scatter becomes the wrist's acceleration (on the default cycle
    36.6 rad/s^2 on joint 6 with none, 5.9 with sigma = 8 mm, where the smoothed normals are
    also closer to the true surface normals: 0.39 deg mean / 1.06 max off them against 0.55 /
    1.90 raw).

    Args:
        vectors: (n, 3) unit vectors at the knots.
        s_mm: (n,) increasing arc length of each knot, mm.
        sigma_mm: the Gaussian's sigma, mm (0: returned as they are, normalised).
        loop_mm: the loop's length when the knots lie on a closed loop (the average wraps).

    Returns:
        (n, 3) unit vectors.

    Raises:
        InputError: shapes, a non-increasing ``s_mm``, or vectors that average to zero.
    """
    v = check_points(vectors, "vectors")
    s = check_array(s_mm, "s_mm", (len(v),))
    sigma = check_number(sigma_mm, "sigma_mm", low=0.0)
    if len(s) > 1 and not np.all(np.diff(s) > 0):
        raise InputError("s_mm must increase along the knots")
    if sigma > 0 and len(v) > 1:
        if loop_mm is not None:
            loop = check_number(loop_mm, "loop_mm", low=float(s[-1] - s[0]), low_open=True)
            ext_s, ext_v = np.concatenate([s - loop, s, s + loop]), np.vstack([v, v, v])
        else:
            ext_s, ext_v = s, v
        lo = np.searchsorted(ext_s, s - 4.0 * sigma)
        hi = np.searchsorted(ext_s, s + 4.0 * sigma, side="right")
        idx = lo[:, None] + np.arange(int((hi - lo).max()))
        inside = idx < hi[:, None]
        idx = np.minimum(idx, len(ext_s) - 1)
        w = np.exp(-0.5 * ((ext_s[idx] - s[:, None]) / sigma) ** 2) * inside
        v = np.einsum("nk,nkd->nd", w, ext_v[idx])
    length = np.linalg.norm(v, axis=1)
    if np.any(length < 1e-6):
        raise InputError(f"vector {int(np.argmin(length))} averages to zero along the path")
    return v / length[:, None]


@dataclass(frozen=True, eq=False)
class NozzleFrames:
    """The nozzle's rotation as a C2 function of arc length: a rotation spline through the
    knot frames (scipy's ``RotationSpline``: continuous angular rate and acceleration).

    Attributes:
        s_mm: (n,) arc length of each knot along the path, increasing, mm.
        frames: (n, 3, 3) the nozzle frame at each knot.
        loop_mm: the closed loop's length, or None for an open path. A loop's spline is built
            through the frames repeated on either side, so it is C2 across the seam too.
    """

    s_mm: np.ndarray
    frames: np.ndarray
    loop_mm: float | None = None
    _spline: Any = field(init=False, repr=False)

    _PAD = 6  # knots repeated on each side of a loop: end conditions fade by ~0.27 per knot

    def __post_init__(self):
        from scipy.spatial.transform import Rotation, RotationSpline

        s = check_array(self.s_mm, "s_mm", (None,), min_rows=2)
        r = check_rotations(self.frames, len(s))
        if not np.all(np.diff(s) > 0):
            raise InputError("s_mm must increase along the knots")
        if self.loop_mm is not None:
            loop = check_number(self.loop_mm, "loop_mm", low=float(s[-1] - s[0]), low_open=True)
            k = np.arange(-min(self._PAD, len(s)), len(s) + min(self._PAD, len(s)) + 1)
            wrap, n = np.floor_divide(k, len(s)), len(s)
            times, keys = s[k % n] + wrap * loop, r[k % n]
        else:
            times, keys = s, r
        object.__setattr__(self, "_spline", RotationSpline(times, Rotation.from_matrix(keys)))

    def __call__(self, s_mm) -> np.ndarray:
        """(N, 3, 3) nozzle rotations at arc lengths ``s_mm`` (N,); a loop's wrap around."""
        s = np.atleast_1d(np.asarray(s_mm, dtype=float))
        if self.loop_mm is not None:
            s = self.s_mm[0] + np.mod(s - self.s_mm[0], self.loop_mm)
        return self._spline(s).as_matrix()


def nozzle_frames(normals, tangents, s_mm, *, loop_mm: float | None = None,
                  tilt_deg: float = 0.0, lead_deg: float = 0.0, smoothing_mm: float = 0.0,
                  max_tilt_deg: float = 90.0, reference=(1.0, 0.0, 0.0)) -> NozzleFrames:
    """The nozzle's rotation along a path from the knots' frames, C2 in arc length.

    The knot normals and tangents are averaged along the path (:func:`smooth_along`,
    ``smoothing_mm``), leaned back to at most ``max_tilt_deg`` from the frame's +z
    (:func:`cap_tilt`), turned into one frame per knot (:func:`knot_frames`) and splined.

    Args:
        normals, tangents: (n, 3) at the knots.
        s_mm: (n,) arc length of each knot along the path, mm.
        loop_mm: the loop's length for a closed path (knot 0 again at ``s_mm[0] + loop_mm``).
        tilt_deg, lead_deg, reference: as :func:`knot_frames`.
        smoothing_mm: sigma of the Gaussian the normals and tangents are averaged with, mm.
    """
    s = check_array(s_mm, "s_mm", (None,), min_rows=2)
    nrm = cap_tilt(smooth_along(normals, s, smoothing_mm, loop_mm=loop_mm), max_tilt_deg)
    tan = smooth_along(tangents, s, smoothing_mm, loop_mm=loop_mm)
    frames = knot_frames(nrm, tan, tilt_deg=tilt_deg, lead_deg=lead_deg, reference=reference)
    return NozzleFrames(s, frames, loop_mm)


def cap_tilt(normals, max_tilt_deg: float) -> np.ndarray:
    """(n, 3) unit normals turned toward +z (in their vertical plane) where they lean more than
    ``max_tilt_deg`` from it; the others unchanged.

    A dispensing nozzle follows the surface normal only so far: on a steep toe (the knots of
    random soles lean up to 45 deg) a wrist that followed it would dip into the belt or the sole.
    """
    check_number(max_tilt_deg, "max_tilt_deg", low=0.0, high=90.0)
    n = np.asarray(normals, dtype=float)
    n = n / np.linalg.norm(n, axis=1, keepdims=True)
    cap = np.radians(max_tilt_deg)
    over = n[:, 2] < np.cos(cap)
    if not over.any():
        return n
    h = n[over].copy()
    h[:, 2] = 0.0
    length = np.linalg.norm(h, axis=1, keepdims=True)
    h = np.divide(h, length, out=np.zeros_like(h), where=length > 0)
    out = n.copy()
    out[over] = np.sin(cap) * h + np.cos(cap) * np.array([0.0, 0.0, 1.0])
    return out


_GAUSS8 = np.polynomial.legendre.leggauss(8)


def path_arc_length(spline, u) -> np.ndarray:
    """(N,) arc length [mm] along a :class:`cell.spline.CatmullRom` from its start to parameters
    ``u`` (N,) (8-point Gauss-Legendre per piece: |P'| is the root of a quartic)."""
    u = np.atleast_1d(np.asarray(u, dtype=float))
    seg, tau = spline.locate(u)
    start = np.concatenate([[0.0], np.cumsum(spline.arc_length())])[seg]
    x, w = _GAUSS8
    tt = (0.5 * (x + 1.0) * tau[:, None])[:, :, None]  # (N, 8, 1)
    c1, c2, c3 = (spline.coeffs[seg, k][:, None] for k in (1, 2, 3))
    v = c1 + tt * (2.0 * c2 + 3.0 * tt * c3)
    return start + 0.5 * tau * (np.sqrt(np.sum(v * v, axis=2)) @ w)


def tcp_along(spline, frames: NozzleFrames, u, standoff_mm: float):
    """TCP targets along a path at parameters ``u`` (N,): ((N, 3) positions ``standoff_mm`` back
    from the path along the nozzle axis, mm; (N, 3, 3) rotations), frame of the path."""
    u = np.atleast_1d(np.asarray(u, dtype=float))
    rot = frames(path_arc_length(spline, u))
    return offset_along_tool(spline(u), rot, standoff_mm), rot


def tool_rotations(normals, tangents, phase, *, tilt_deg: float = 0.0, lead_deg: float = 0.0,
                   reference=(1.0, 0.0, 0.0)) -> np.ndarray:
    """Nozzle frames at samples, slerped knot to knot at the fractional knot index ``phase``.

    The per-knot frames are :func:`knot_frames`; phase in (n-1, n] interpolates from the last
    knot back to the first (closed loops). The angular velocity jumps at every knot: for
    trajectories use :func:`nozzle_frames` (C2).

    Args:
        normals, tangents: (n, 3) at the knots.
        phase: (N,) fractional knot index per sample, in [0, n].
        tilt_deg, lead_deg, reference: as :func:`knot_frames`.

    Returns:
        (N, 3, 3) rotation matrices, frame of the normals.
    """
    from scipy.spatial.transform import Rotation, Slerp

    frames = knot_frames(normals, tangents, tilt_deg=tilt_deg, lead_deg=lead_deg,
                         reference=reference)
    phase = np.asarray(phase, dtype=float).reshape(-1)
    n = len(frames)
    if not np.isfinite(phase).all() or phase.min() < -1e-9 or phase.max() > n + 1e-9:
        raise InputError(f"phase must be finite and in [0, {n}] for {n} knots, got "
                         f"[{np.nanmin(phase):.6g}, {np.nanmax(phase):.6g}]")
    keys = Rotation.from_matrix(np.concatenate([frames, frames[:1]]))
    return Slerp(np.arange(n + 1), keys)(np.clip(phase, 0, n)).as_matrix()


def offset_along_tool(positions_mm, rotations, standoff_mm: float) -> np.ndarray:
    """TCP targets ``standoff_mm`` back from the surface points along the nozzle axis (mm)."""
    p = check_points(positions_mm, "positions_mm")
    r = check_rotations(rotations, len(p))
    return p - check_number(standoff_mm, "standoff_mm") * r[:, :, 2]
