"""Timing laws: how fast a trajectory runs along a fixed Catmull-Rom path.

A timing law maps time t [s] to the spline parameter u(t) and its derivatives; the trajectory
is then ``pos = P(u)``, ``vel = P'(u) u'`` and ``acc = P''(u) u'^2 + P'(u) u''``.

- ``uniform-scale`` (the paper, Eq. 10-12): u = t / k, one factor for the whole path. Erratum:
  acceleration scales with the square of time, so ``k_acc = sqrt(a_max_planned / a_limit)``;
  Eq. 10 as printed (no square root) violates the limit. :func:`uniform_scale_factor` offers
  the printed form only so that a test can show it fails.
- ``time-optimal``: the fastest traversal of the path with |v| <= v_max and |a| <= a_max
  (tangential and centripetal parts together), by a backward-forward pass in the phase plane
  (x = u'^2 over u), see :func:`phase_plane`.
- ``constant-speed``: the same pass with the speed capped at a set cruise speed, so the tool
  cruises at that speed, ramps at the acceleration limit at the ends and slows only where the
  curvature forces it (v^2 kappa <= a_max).

Limits apply to the Euclidean norms of TCP velocity and acceleration, or to each Cartesian axis
with ``per_axis=True`` (box constraints, as toppra expresses them). The phase-plane laws also take
joint limits along the same path (``joints=``, a :class:`cell.jointlimits.JointPath`: the joints
q(u) as a piecewise cubic, with per-joint velocity and acceleration limits): with u' = sqrt(x)
and u'' = w, q' u' and q'' x + q' w are what the joints do, so joint limits are box constraints
of the same form as the per-axis ones, on more coordinates.
"""

from __future__ import annotations

import logging
import math
import warnings
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .checks import check_number
from .errors import CellWarning, InputError, LimitError
from .spline import CatmullRom, max_speed, real_roots_cubic

if TYPE_CHECKING:
    from .jointlimits import JointPath

__all__ = ["Limits", "UniformScale", "PhasePlane", "uniform_scale_factor", "phase_plane",
           "grid_breaks", "slope_peaks", "acceleration_peaks"]

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class Limits:
    """Kinematic limits of the TCP.

    Attributes:
        v_max: speed limit in [mm/s].
        a_max: acceleration limit in [mm/s^2].
        per_axis: apply both limits to each Cartesian axis instead of to the norms.
    """

    v_max: float
    a_max: float
    per_axis: bool = False


@dataclass(frozen=True, eq=False)
class UniformScale:
    """The paper's law: u = t / k; ``k`` in [s per unit of u]."""

    k: float
    u_end: float

    @property
    def duration(self) -> float:
        """Motion time in [s]."""
        return self.k * self.u_end

    def param(self, t: np.ndarray):
        """(u, u', u'') at times ``t`` (clamped to [0, duration]); u' and u'' are constant,
        returned with shape (1,)."""
        u = np.divide(t, self.k, dtype=float)
        np.clip(u, 0.0, self.u_end, out=u)
        return u, np.full(1, 1.0 / self.k), np.zeros(1)

    def time_at(self, u: np.ndarray) -> np.ndarray:
        """Times [s] at which the law reaches parameters ``u``."""
        return np.asarray(u, dtype=float) * self.k


@dataclass(frozen=True, eq=False)
class PhasePlane:
    """A phase-plane law: u'' constant on each grid interval, so u'^2 is piecewise linear in u.

    Attributes:
        u: (M+1,) grid of spline parameters.
        t: (M+1,) time [s] at each grid point.
        ud: (M+1,) u' at each grid point.
        udd: (M,) u'' on each interval.
        stretch: factor by which the grid solution was slowed so that the limits hold
            everywhere between grid points, not only at them (>= 1; 1.002-1.005 on the paper's tasks).
    """

    u: np.ndarray
    t: np.ndarray
    ud: np.ndarray
    udd: np.ndarray
    stretch: float = 1.0

    @property
    def duration(self) -> float:
        """Motion time in [s]."""
        return float(self.t[-1])

    def param(self, t: np.ndarray):
        """(u, u', u'') at times ``t`` (each shaped like ``t``)."""
        t = np.asarray(t, dtype=float)
        j = np.clip(np.searchsorted(self.t, t, side="right") - 1, 0, len(self.udd) - 1)
        tau = t - self.t[j]
        w = self.udd[j]
        ud = self.ud[j] + w * tau
        u = np.clip(self.u[j] + tau * (self.ud[j] + 0.5 * w * tau), self.u[0], self.u[-1])
        return u, ud, w

    def time_at(self, u: np.ndarray) -> np.ndarray:
        """Times [s] at which the law reaches parameters ``u`` (inverse of :meth:`param`)."""
        u = np.asarray(u, dtype=float)
        j = np.clip(np.searchsorted(self.u, u, side="right") - 1, 0, len(self.udd) - 1)
        du = u - self.u[j]
        s, w = self.ud[j], self.udd[j]
        # root of w tau^2 / 2 + s tau - du = 0 in its cancellation-free form
        with np.errstate(divide="ignore", invalid="ignore"):
            tau = 2.0 * du / (s + np.sqrt(np.maximum(s * s + 2.0 * w * du, 0.0)))
        return self.t[j] + np.where(du > 0, tau, 0.0)


def uniform_scale_factor(spline: CatmullRom, limits: Limits, *, printed: bool = False,
                         joints: JointPath | None = None):
    """The paper's time-scaling factor ``k`` (Eq. 10-11), with the exact path maxima.

    Args:
        spline: the path with its unscaled knot times.
        limits: the robot's limits.
        printed: use Eq. 10 as printed (``k_acc = a_max / a_r,max``), which violates the limit;
            the default is the correct ``k_acc = sqrt(a_max / a_r,max)``.
        joints: the joints along the same path with their limits: under u = t / k the joints
            move at q' / k and accelerate at q'' / k^2, so k also covers max |q'| / v_j and
            sqrt(max |q''| / a_j) (exact: q' is a quadratic, q'' linear on each interval).

    Returns:
        ``(k, k_vel, k_acc)``.
    """
    if limits.per_axis:
        v = float(spline.max_abs_axis_speed_per_segment().max())
        a = float(spline.max_abs_axis_acceleration_per_segment().max())
    else:
        v = float(spline.max_speed_per_segment().max())
        a = float(spline.max_acceleration_per_segment().max())
    k_vel = v / limits.v_max
    k_acc = a / limits.a_max if printed else np.sqrt(a / limits.a_max)
    if joints is not None:
        c, h = joints.coeffs, np.diff(joints.params)[:, None]
        k_vel = max(k_vel, float((slope_peaks(c, h) / joints.velocity_limit).max()))
        q2 = np.maximum(np.abs(2.0 * c[:, 2]), np.abs(2.0 * c[:, 2] + 6.0 * h * c[:, 3]))
        k_acc = max(k_acc, float(np.sqrt((q2 / joints.acceleration_limit).max())))
    return max(k_vel, k_acc), k_vel, k_acc


# ---- phase plane ---------------------------------------------------------------------------------


def grid_breaks(spline: CatmullRom, grid: int) -> np.ndarray:
    """The phase-plane grid: about ``grid`` intervals, at least 4 per segment, equal parameter
    steps within a segment, never across a knot (where P'' jumps). A joint path solved on these
    breaks is timed on the same grid (:func:`phase_plane` with ``joints``)."""
    h = np.diff(spline.params)
    return spline.breaks(np.maximum(4, np.ceil(grid * h / h.sum())).astype(np.int64))


def slope_peaks(coeffs: np.ndarray, h: np.ndarray) -> np.ndarray:
    """(M, d) exact max of |c'(tau)| over each interval [0, h] of piecewise cubics.

    Args:
        coeffs: (M, 4, d) coefficients of c(tau) = c0 + c1 tau + c2 tau^2 + c3 tau^3.
        h: (M, 1) interval lengths.

    c' is a quadratic: its largest magnitude is at an end or at its vertex.
    """
    c1, c2, c3 = coeffs[:, 1], coeffs[:, 2], coeffs[:, 3]
    with np.errstate(divide="ignore", invalid="ignore"):
        tv = np.where(c3 != 0.0, -c2 / (3.0 * c3), 0.0)
    tv = np.clip(tv, 0.0, h)
    vals = [np.abs(c1 + t * (2.0 * c2 + 3.0 * t * c3)) for t in (0.0 * h, h, tv)]
    return np.maximum(np.maximum(vals[0], vals[1]), vals[2])


def acceleration_peaks(coeffs: np.ndarray, h: np.ndarray, x0: np.ndarray,
                       w: np.ndarray) -> np.ndarray:
    """(M, d) exact max over each interval of |c''(u) x + c'(u) w|: the second time derivative
    of coordinates c(u) under a phase-plane law.

    Args:
        coeffs: (M, 4, d) piecewise cubics c(u) in tau = u - (interval start).
        h: (M,) interval lengths.
        x0: (M,) u'^2 at each interval's start (it grows linearly, by 2 w per unit of u).
        w: (M,) u'', constant on each interval.

    On an interval the result is a quadratic in tau, A0 + A1 tau + A2 tau^2: its largest
    magnitude is at an end or at its vertex.
    """
    c1, c2, c3 = coeffs[:, 1], 2.0 * coeffs[:, 2], coeffs[:, 3]
    xj, wj, hh = x0[:, None], w[:, None], h[:, None]
    a0 = c2 * xj + c1 * wj
    a1 = 3.0 * wj * c2 + 6.0 * c3 * xj
    a2 = 15.0 * wj * c3
    with np.errstate(divide="ignore", invalid="ignore"):
        tv = np.where(a2 != 0.0, -a1 / (2.0 * a2), 0.0)
    tv = np.where((tv > 0.0) & (tv < hh), tv, 0.0)
    vals = [np.abs(a0 + t * (a1 + t * a2)) for t in (0.0 * hh, hh, tv)]
    return np.maximum(np.maximum(vals[0], vals[1]), vals[2])


def _scan(du, mvc, x_first: float, x_last: float, fwd, bwd, cap, norms) -> np.ndarray:
    """Largest profile x = u'^2 on the grid with x <= mvc whose u'' = (x_{j+1} - x_j) / (2 du_j)
    keeps every constraint at both ends of each interval, from ``x_first`` to ``x_last``.

    A backward pass finds at each grid point the largest x from which the path can still be
    followed to its end (toppra's controllable sets, here in closed form: each constraint
    bounds x_j by an affine or root expression of x_{j+1}), then a forward pass accelerates as
    hard as allowed within them (backward first: near the maximum-velocity curve a constraint
    may admit u'' of one sign only). Every constraint is the law's own at the grid points, so
    only the inside of an interval is left for :func:`_accel_ratio` to check.

    Args:
        du: (M,) interval lengths in u.
        mvc: (M+1,) bound on x at the grid points.
        x_first, x_last: x at the ends (0: at rest; where the path rests in u, its bound).
        fwd, bwd: None, or (alpha, beta), each (M, r): the box constraints (per-axis TCP
            limits, joints) as bounds x_{j+1} <= alpha x_j + beta and x_j <= alpha x_{j+1} +
            beta (:func:`_box_rows`: the backward ones rising); cap: (M,) the falling backward
            bounds' cap on x_j.
        norms: None, or (aa, bb, ab, a): the norm limit |A x_j + B x_{j+1}| <= a at each
            interval's start and end as |A|^2, |B|^2, A.B, each (M, 2).

    The one sequential part of the law, as a plain Python loop over floats: 3.4 ms for the 2040
    intervals of the default cycle's plan (norm limits; 4.7 ms with per-axis and joint limits;
    CPU time, three rows and two norm roots per interval and pass). Measured on the default
    cycle's plan (169-knot rim, constant speed, plan and 1 kHz samples, CPU s): numpy
    0.009-0.017 every time; the numba kernels this replaces 0.0017 warm, but 0.22 for the first
    plan of a process (cache load, numba already imported; its import is another ~0.16) and 6.0
    on a fresh clone (compiling). A command plans once or a few times, so numpy wins it; a
    dataset worker pays ~10 ms a cycle of ~5 s.
    """
    m = len(du)
    k = mvc.tolist()
    rows = fwd is not None and bwd is not None
    inf = math.inf
    zero3 = [(0.0, 0.0, 0.0, inf, inf, inf)] * m
    if rows:  # three rows per interval suffice to follow the lower envelope (see _three)
        rf = np.column_stack([*_three(fwd[0], fwd[1], mvc[:-1])]).tolist()
        rb = np.column_stack([*_three(bwd[0], bwd[1], mvc[1:])]).tolist()
        caps = cap.tolist()
    else:
        rf = rb = zero3
        caps = [inf] * m
    if norms is not None:  # |A x_j + B x_{j+1}| <= a as x_{j+1} <= c1 x_j + sqrt(c2 x_j^2 + c3)
        nf = np.column_stack(_norm_roots(norms[1], norms[0], norms[2], norms[3])).tolist()
        nb = np.column_stack(_norm_roots(norms[0], norms[1], norms[2], norms[3])).tolist()
    else:
        nf = nb = [(0.0, 0.0, inf, 0.0, 0.0, inf)] * m
    sqrt = math.sqrt
    k[m] = min(k[m], x_last)
    for j in range(m - 1, -1, -1):  # backward: the most x that can still reach the end
        y = k[j + 1]
        a0, a1, a2, b0, b1, b2 = rb[j]
        c0, d0, e0, c1, d1, e1 = nb[j]
        top = min(k[j], caps[j], a0 * y + b0, a1 * y + b1, a2 * y + b2,
                  c0 * y + sqrt(max(d0 * y * y + e0, 0.0)),
                  c1 * y + sqrt(max(d1 * y * y + e1, 0.0)))
        k[j] = top if top > 0.0 else 0.0
    x = [0.0] * (m + 1)
    x[0] = min(x_first, k[0])
    for j in range(m):  # forward: accelerate as hard as allowed, within what can still stop
        y = x[j]
        a0, a1, a2, b0, b1, b2 = rf[j]
        c0, d0, e0, c1, d1, e1 = nf[j]
        top = min(k[j + 1], a0 * y + b0, a1 * y + b1, a2 * y + b2,
                  c0 * y + sqrt(max(d0 * y * y + e0, 0.0)),
                  c1 * y + sqrt(max(d1 * y * y + e1, 0.0)))
        x[j + 1] = top if top > 0.0 else 0.0
    return np.array(x)


def _three(alpha: np.ndarray, beta: np.ndarray, upto: np.ndarray):
    """Of the lines y -> alpha_i y + beta_i (M, r), the three per interval that make their
    lower envelope over y in [0, upto] (M,): the lowest at 0, the lowest at ``upto``, and the
    lowest where those two cross. Exact for envelopes of up to three pieces, which is what the
    scan meets (more would only cap less, and the exact check after the scan catches it).
    Returns (alpha (M, 3), beta (M, 3)); missing rows are (0, inf)."""
    a = np.where(np.isfinite(beta), alpha, 0.0)
    top = np.minimum(upto, 1e300)[:, None]
    i0 = np.argmin(beta, axis=1)
    i1 = np.argmin(a * top + beta, axis=1)
    r = np.arange(len(a))
    a0, b0, a1, b1 = a[r, i0], beta[r, i0], a[r, i1], beta[r, i1]
    with np.errstate(divide="ignore", invalid="ignore"):
        yc = np.where((i0 != i1) & (a0 != a1), (b1 - b0) / (a0 - a1), 0.0)
    yc = np.clip(np.nan_to_num(yc, nan=0.0, posinf=0.0, neginf=0.0), 0.0, top[:, 0])
    i2 = np.argmin(a * yc[:, None] + beta, axis=1)
    return np.stack([a0, a1, a[r, i2]], axis=1), np.stack([b0, b1, beta[r, i2]], axis=1)


def _norm_roots(pp: np.ndarray, qq: np.ndarray, pq: np.ndarray, a: float):
    """The largest v with pp v^2 + 2 pq v y + qq y^2 <= a^2 as v = c1 y + sqrt(c2 y^2 + c3),
    for the two norm constraints of each interval (pp, qq, pq: (M, 2)): columns c1, c2, c3 of
    the first then the second (c3 = inf where v is not bounded)."""
    ok = pp > 0
    safe = np.where(ok, pp, 1.0)
    c1 = np.where(ok, -pq / safe, 0.0)
    c2 = np.where(ok, (pq * pq - pp * qq) / safe**2, 0.0)  # <= 0 (Cauchy-Schwarz)
    c3 = np.where(ok, a * a / safe, np.inf)
    return c1[:, 0], c2[:, 0], c3[:, 0], c1[:, 1], c2[:, 1], c3[:, 1]


def _box_rows(du, bs, cs, be, ce, a) -> tuple[tuple, tuple, np.ndarray]:
    """Box constraints |b_i u'' + c_i x| <= a_i on coordinates i (u-derivatives b = c', c = c''
    at each interval's start, bs, cs: (M, d), and end, be, ce), as the scan's affine bounds.

    With u'' = (x_{j+1} - x_j) / (2 du) each is -a <= p x_{j+1} + q x_j <= a: at the start
    p = b / (2 du), q = c - b / (2 du); at the end p = b / (2 du) + c, q = -b / (2 du). That
    bounds x_{j+1} <= (a - sgn(p) q x_j) / |p| and x_j <= (a - sgn(q) p x_{j+1}) / |q|.
    ``a``: (d,) limits. Returns ``(fwd, bwd)``, each (alpha, beta) of shape (M, 2 d).
    """
    g = (0.5 / du)[:, None]
    p = np.hstack([bs * g, be * g + ce])
    q = np.hstack([cs - bs * g, -be * g])
    lim = np.concatenate([a, a])
    with np.errstate(divide="ignore", invalid="ignore"):
        fwd = (np.where(p != 0, -q / np.where(p != 0, p, 1.0), 0.0),
               np.where(p != 0, lim / np.abs(np.where(p != 0, p, 1.0)), np.inf))
        bwd = (np.where(q != 0, -p / np.where(q != 0, q, 1.0), 0.0),
               np.where(q != 0, lim / np.abs(np.where(q != 0, q, 1.0)), np.inf))
    return (fwd, *_falling(*bwd))


def _falling(alpha: np.ndarray, beta: np.ndarray):
    """The backward bounds x_j <= min_i(alpha_i x_{j+1} + beta_i) (M, r), split: the rising
    lines (alpha >= 0, the others set to inf), and ``cap`` (M,), the most the falling lines
    let x_j be for any x_{j+1} >= 0 (inf where none falls).

    Over x_{j+1} in [0, K] the concave bound is largest at min(rising(K), cap): where a
    rising and a falling line cross, or at 0 for a falling line alone (max over y of
    min(rising(y), falling(y)) is the least crossing value, as rising lines only grow and
    falling ones only drop). Taking the falling lines at the largest x_{j+1} the path allows
    instead made the law 1.5-8 % slower on grids of 2000-500 intervals."""
    fall = (alpha < 0) & np.isfinite(beta)
    cap = np.full(len(alpha), np.inf)
    rows = np.flatnonzero(fall.any(axis=1))
    if rows.size:
        a, b, f = alpha[rows], beta[rows], fall[rows]
        rise = ~f & np.isfinite(b)
        with np.errstate(divide="ignore", invalid="ignore"):
            y = (b[:, None, :] - b[:, :, None]) / (a[:, :, None] - a[:, None, :])  # [r, f]
            at = a[:, None, :] * np.maximum(y, 0.0) + b[:, None, :]
        pair = np.where(rise[:, :, None] & f[:, None, :], at, np.inf).min(axis=(1, 2))
        alone = np.where(f, b, np.inf).min(axis=1)
        cap[rows] = np.minimum(pair, alone)
    return (alpha, np.where(fall, np.inf, beta)), cap


def _axis_capacity(tk: np.ndarray, nk: np.ndarray, a, side: int) -> tuple[np.ndarray, np.ndarray]:
    """Per interval and coordinate, the bound on the tangential acceleration y at speed^2 z from
    |y tk_i + z nk_i| <= a_i, as arrays (A, B) of the bound's magnitude A - B z: side +1 for the
    upper bound y <= A - B z, -1 for the lower bound y >= -(A - B z). A coordinate without a
    tangent component bounds nothing here (A = inf, B = 0; its |z nk_i| <= a_i is a speed bound).
    ``a``: a number, or (d,) limits per coordinate."""
    use = np.abs(tk) > 1e-12
    safe = np.where(use, tk, 1.0)
    return np.where(use, a / np.abs(safe), np.inf), np.where(use, side * nk / safe, 0.0)


def _accel_ratio(fine: CatmullRom, x: np.ndarray, w: np.ndarray, limits: Limits,
                 joints: JointPath | None = None) -> np.ndarray:
    """(M,) exact max over each grid interval of |acceleration| / a_max for the profile (x, w),
    and of |joint acceleration| / its limit with ``joints`` (on the same grid).

    On an interval, x = u'^2 is linear and u'' = w constant, so the acceleration
    acc(tau) = A0 + A1 tau + A2 tau^2 is a quadratic per axis: its norm peaks at an end or at a
    real root of d|acc|^2/dtau (a cubic); per axis at an end or at the vertex.
    """
    h = np.diff(fine.params)
    if joints is None:
        joint = 0.0
    else:
        joint = (acceleration_peaks(joints.coeffs, h, x[:-1], w)
                 / joints.acceleration_limit).max(axis=1)
    if limits.per_axis:
        return np.maximum(acceleration_peaks(fine.coeffs, h, x[:-1], w).max(axis=1)
                          / limits.a_max, joint)
    c1, c2, c3 = fine.coeffs[:, 1], 2.0 * fine.coeffs[:, 2], fine.coeffs[:, 3]
    xj, wj = x[:-1, None], w[:, None]
    A0 = c2 * xj + c1 * wj
    A1 = 3.0 * wj * c2 + 6.0 * c3 * xj
    A2 = 15.0 * wj * c3
    d00, d01, d02, d11, d12, d22 = (np.sum(p * q, axis=1) for p, q in
                                    ((A0, A0), (A0, A1), (A0, A2), (A1, A1), (A1, A2), (A2, A2)))
    # d|acc|^2/dtau / 2 = A0.A1 + (2 A0.A2 + A1.A1) tau + 3 A1.A2 tau^2 + 2 A2.A2 tau^3
    roots = real_roots_cubic(np.column_stack([2.0 * d22, 3.0 * d12, 2.0 * d02 + d11, d01]), h)
    t = np.column_stack([np.zeros_like(h), h, roots])[:, :, None]  # (M, 5, 1) candidates
    acc = A0[:, None] + t * (A1[:, None] + t * A2[:, None])
    return np.maximum(np.sqrt(np.sum(acc * acc, axis=2).max(axis=1)) / limits.a_max, joint)


# Where the grid solution overshoots an acceleration limit inside an interval by more than
# _CAP_TOL, the speed is capped at the interval's ends and the profile solved again on the same
# grid, at most _CAP_ROUNDS times; what remains is removed by the stretch. Measured on the
# default cycle's fast plan with joint limits (2040 intervals): 4 cap rounds give 2.6205 s,
# stretch 1.00005, in 54 ms; halving the overshooting intervals instead (3 rounds, to 0.1 %)
# 2.6212 s, stretch 1.0006, in 150 ms.
_CAP_ROUNDS = 4
_CAP_TOL = 1e-4



def _norm(v: np.ndarray) -> np.ndarray:
    return np.sqrt(v[:, 0] ** 2 + v[:, 1] ** 2 + v[:, 2] ** 2)


def _box_bound(tk: np.ndarray, nk: np.ndarray, a, k: np.ndarray | None = None,
               a_norm: float = 0.0) -> np.ndarray:
    """(M,) largest x at which some y satisfies every box row |y tk_i + x nk_i| <= a_i
    (tk, nk: (M, r); a: (r,)), and with ``k`` the norm limit y^2 + |k|^2 x^2 <= a_norm^2: the
    true maximum-velocity curve, not only where y = 0 is admissible.

    Each row admits an interval of y whose ends move linearly with x; the intervals meet while
    every row's upper end is above every other row's lower end: for rows i, j,
    A_i + A_j >= (B_i + B'_j) x. Against the norm's interval [-S(x), S(x)],
    S = sqrt(a^2 - |k|^2 x^2), a row's end B x - A meets S where
    (B^2 + |k|^2) x^2 - 2 A B x + A^2 - a^2 = 0. A row without y bounds x by |nk_i| x <= a_i.
    """
    up_a, up_b = _axis_capacity(tk, nk, a, +1)  # y <= A - B x
    lo_a, lo_b = _axis_capacity(tk, nk, a, -1)  # y >= -(A - B x)
    idle = (np.abs(tk) <= 1e-12) & (nk != 0)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.where(idle, a / np.abs(np.where(idle, nk, 1.0)), np.inf).min(axis=1)
        sum_a = up_a[:, :, None] + lo_a[:, None, :]
        sum_b = up_b[:, :, None] + lo_b[:, None, :]
        pair = np.where(sum_b > 0, sum_a / np.where(sum_b > 0, sum_b, 1.0), np.inf)
        out = np.minimum(out, pair.min(axis=(1, 2)))
        if k is not None:
            kk2 = np.sum(k * k, axis=1)[:, None]
            for aa, bb in ((up_a, up_b), (lo_a, lo_b)):
                disc = a_norm**2 * (bb * bb + kk2) - kk2 * aa * aa
                root = (aa * bb + np.sqrt(np.maximum(disc, 0.0))) / (bb * bb + kk2)
                hit = (bb > 0) & (disc >= 0) & np.isfinite(aa)
                out = np.minimum(out, np.where(hit, root, np.inf).min(axis=1))
    return out


def _norm_bound(d1: np.ndarray, d2: np.ndarray, a: float, bs=None, cs=None, lim=None):
    """(M,) largest x at which some u'' keeps |P' u'' + P'' x| <= a, and the box rows
    |b u'' + c x| <= lim with them (bs, cs: (M, r)): x |P''_perp| <= a, P''_perp the part of
    P'' across P' (all of it where P' = 0); the rows against the norm in the coordinates
    y = |P'| u'' + (P''.e) x, where the norm is y^2 + |P''_perp|^2 x^2 <= a^2."""
    sig = _norm(d1)
    moving = sig > 1e-12 * max(float(sig.max()), 1e-300)
    e = d1 / np.where(moving, sig, 1.0)[:, None]
    along = np.where(moving, np.sum(d2 * e, axis=1), 0.0)
    perp = d2 - along[:, None] * e
    with np.errstate(divide="ignore"):
        out = np.where(_norm(perp) > 0, a / _norm(perp), np.inf)
    if bs is not None:
        s_ = np.where(moving, sig, 1.0)[:, None]
        tk = np.where(moving[:, None], bs / s_, 0.0)
        nk = np.where(moving[:, None], cs - bs * along[:, None] / s_, 0.0)
        out = np.where(moving, np.minimum(out, _box_bound(tk, nk, lim, perp, a)), out)
    return out


def _at_points(per_interval: np.ndarray) -> np.ndarray:
    """(M+1, ...) the larger of the two neighbouring intervals' values at each grid point."""
    return np.maximum(np.concatenate([per_interval[:1], per_interval]),
                      np.concatenate([per_interval, per_interval[-1:]]))


def _profile(fine: CatmullRom, limits: Limits, joints: JointPath | None = None,
             max_rate: float | None = None):
    """The time-optimal law's problem on the grid ``fine.params``: a function
    ``solve(mvc) -> (x, w)`` (x = u'^2 at the grid points, u'' per interval) and the bound on
    x ``mvc`` (M+1,) to give it.

    The constraints in the law's own variables, vectorised: the speed limits as bounds on x
    (with the exact max of |P'| and |q'| over both neighbouring intervals, so they hold inside
    them too), the acceleration limits as constraints on (x_j, x_{j+1}) at both ends of each
    interval, and the maximum-velocity curve they leave; ``solve`` is the scan. ``joints`` (on
    the same grid) adds the joints' limits; ``max_rate`` caps u'.
    """
    v, a, per_axis = float(limits.v_max), float(limits.a_max), bool(limits.per_axis)
    params, coeffs = fine.params, fine.coeffs
    du = np.diff(params)
    h = du[:, None]
    c1, c2, c3 = coeffs[:, 1], coeffs[:, 2], coeffs[:, 3]
    d1s, d2s = c1, 2.0 * c2
    d1e, d2e = c1 + h * (2.0 * c2 + 3.0 * h * c3), 2.0 * c2 + 6.0 * h * c3
    # the exact max over the interval of |P'| (norm: ends and roots of P'.P''; per axis: ends
    # and the vertex of each quadratic P'_k)
    if per_axis:
        pmax = fine.max_abs_axis_speed_per_segment().max(axis=1)
    else:
        pmax = max_speed(params, coeffs)
    with np.errstate(divide="ignore"):
        pm = _at_points(pmax)
        x_cap = np.where(pm > 0, (v / pm) ** 2, np.inf)
    if max_rate is not None:
        x_cap = np.minimum(x_cap, max_rate**2)
    # box rows (per-axis TCP limits, joints): u-derivatives at each interval's start and end
    boxes = [(d1s, d2s, d1e, d2e, np.full(3, a))] if per_axis else []
    if joints is not None:
        jc = joints.coeffs
        qs, qss = jc[:, 1], 2.0 * jc[:, 2]
        qe, qee = jc[:, 1] + h * (2.0 * jc[:, 2] + 3.0 * h * jc[:, 3]), 2.0 * jc[:, 2] + 6.0 * h * jc[:, 3]
        with np.errstate(divide="ignore"):
            x_cap = np.minimum(x_cap, ((joints.velocity_limit / _at_points(slope_peaks(jc, h)))
                                       ** 2).min(axis=1))
        boxes.append((qs, qss, qe, qee, joints.acceleration_limit))
    mvc = x_cap.copy()
    fwd = bwd = cap = norms = None
    start: tuple = ()
    end: tuple = ()
    if boxes:
        bs, cs, be, ce, lim = (np.hstack(cols) if cols[0].ndim > 1 else np.concatenate(cols)
                               for cols in zip(*boxes, strict=True))
        fwd, bwd, cap = _box_rows(du, bs, cs, be, ce, lim)
        mvc[:-1] = np.minimum(mvc[:-1], _box_bound(bs, cs, lim))
        mvc[1:] = np.minimum(mvc[1:], _box_bound(be, ce, lim))
        start, end = (bs, cs, lim), (be, ce, lim)
    if not per_axis:
        g = (0.5 / du)[:, None]
        A = np.stack([d2s - d1s * g, -d1e * g], axis=1)  # (M, 2, 3): start, end
        B = np.stack([d1s * g, d1e * g + d2e], axis=1)
        norms = (np.sum(A * A, axis=2), np.sum(B * B, axis=2), np.sum(A * B, axis=2), a)
        mvc[:-1] = np.minimum(mvc[:-1], _norm_bound(d1s, d2s, a, *start))
        mvc[1:] = np.minimum(mvc[1:], _norm_bound(d1e, d2e, a, *end))
    # at rest at both ends: x = 0, or where the path rests in u (P' = 0) as fast as allowed
    speed0, speed1 = float(_norm(d1s[:1])[0]), float(_norm(d1e[-1:])[0])
    scale = max(float(pmax.max()), 1e-300)
    x_first = float(mvc[0]) if speed0 <= 1e-9 * scale else 0.0
    x_last = float(mvc[-1]) if speed1 <= 1e-9 * scale else 0.0

    def solve(bound: np.ndarray):
        x = _scan(du, bound, x_first, x_last, fwd, bwd, cap, norms)
        if not np.all(np.isfinite(x)):
            bad = int(np.flatnonzero(~np.isfinite(x))[0])
            raise LimitError(f"no finite speed bound at path parameter u = {fine.params[bad]:.6g}")
        return x, np.diff(x) / (2.0 * du)

    return solve, mvc


def phase_plane(spline: CatmullRom, limits: Limits, *, rest: bool = True, grid: int = 2000,
                joints: JointPath | None = None, max_rate: float | None = None) -> PhasePlane:
    """Time-optimal timing along ``spline`` under ``limits`` (backward-forward phase plane).

    The path parameter range is split into about ``grid`` intervals (at least 4 per segment,
    never across a knot, where P'' jumps: :func:`grid_breaks`). The law has u'' constant on each
    interval (u'^2 = x linear in u), so everything inside an interval is a polynomial. A
    backward-forward scan (:func:`_scan`) finds the largest x with |v| <= v_max and
    |P' u'' + P'' u'^2| <= a_max (the norm, or per axis with ``per_axis``), and the joints'
    limits with ``joints``, at both ends of every interval, at rest at both ends of the path.
    The speed limits then hold everywhere by construction (x at a grid point is bounded with the
    exact maximum of |P'| and |q'| over both neighbouring intervals); for acceleration the exact
    maximum inside every interval is computed, the speed is capped where an interval overshoots
    and the profile solved again (a few rounds at most), and what overshoot remains is removed
    by slowing the whole law by the needed factor (``stretch``, 1.00005 on the default cycle's
    fast plan): the limits hold everywhere, not only at grid points.

    Args:
        spline: the geometric path.
        limits: speed and acceleration limits (norms, or per axis).
        rest: start and stop at rest. Always true here: open splines have P' = 0 at their
            ends, periodic ones are brought to rest at the seam.
        grid: about how many grid intervals to use (ignored with ``joints``).
        joints: the joints along the same path with their velocity and acceleration limits
            (:class:`cell.jointlimits.JointPath`, a piecewise cubic q(u) over the path's
            parameter range): held in the same way, exactly between grid points too. The grid
            is then the union of the joint path's and the spline's breakpoints (solve the joint
            path on :func:`grid_breaks` for the usual grid).
        max_rate: the largest u' allowed [u per s]; for a path parameterised by the time of a
            given timing, 1 means never faster than that timing.

    Raises:
        LimitError: the path cannot be traversed (no admissible speed somewhere inside), or a
            ``max_rate`` that is not a positive number.
        InputError: a joint path that does not span the path's parameter range.
    """
    if not rest:
        raise LimitError("phase-plane laws always start and stop at rest", "rest")
    if max_rate is not None:
        max_rate = check_number(max_rate, "max_rate", positive=True)
    if joints is None:
        breaks = grid_breaks(spline, grid)
    else:
        jb = np.asarray(joints.params, dtype=float)
        if jb[0] != spline.params[0] or jb[-1] != spline.params[-1]:
            raise InputError("the joint path must span the path's parameter range "
                             f"[{spline.params[0]:g}, {spline.params[-1]:g}], got "
                             f"[{jb[0]:g}, {jb[-1]:g}]")
        # both are polynomial on every interval of the union of their breakpoints
        breaks = np.union1d(jb, spline.params)
    fine = spline.refine(breaks)
    jfine = None if joints is None else joints.refine(breaks)
    solve, mvc = _profile(fine, limits, jfine, max_rate)
    x, w = solve(mvc)
    ratio = _accel_ratio(fine, x, w, limits, jfine)
    for _ in range(_CAP_ROUNDS):
        # the constraints hold at the grid points; where an interval overshoots inside, cap
        # the speed at its ends by the overshoot (its accelerations scale with x there) and
        # solve again: slower there only
        bad = np.flatnonzero(ratio > 1.0 + _CAP_TOL)
        if len(bad) == 0:
            break
        mvc = mvc.copy()
        mvc[bad] = np.minimum(mvc[bad], x[bad] / ratio[bad])
        mvc[bad + 1] = np.minimum(mvc[bad + 1], x[bad + 1] / ratio[bad])
        x, w = solve(mvc)
        ratio = _accel_ratio(fine, x, w, limits, jfine)
    stretch = max(1.0, float(np.sqrt(ratio.max())))
    if stretch > 1.0:
        x, w = x / stretch**2, w / stretch**2
    ud = np.sqrt(x)
    denom = ud[:-1] + ud[1:]
    if np.any(denom <= 0):
        j = int(np.flatnonzero(denom <= 0)[0])
        raise LimitError(f"the path cannot be traversed near u = {fine.params[j]:.6g} "
                         "(no admissible speed there)")
    t = np.concatenate([[0.0], np.cumsum(2.0 * np.diff(fine.params) / denom)])
    if stretch > 1.01:  # a re-timing: said with the result (a CellWarning), not only logged
        warnings.warn(f"phase-plane grid too coarse: the law was slowed {stretch:.4f}x to hold "
                      "the limits between its grid points (a finer grid avoids it: plan's "
                      "--grid)", CellWarning, stacklevel=2)
    return PhasePlane(fine.params, t, ud, w, stretch)
