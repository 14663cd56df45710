"""Timing laws: how fast a trajectory runs along a fixed Catmull-Rom path.

A timing law maps time t [s] to the spline parameter u(t) and its derivatives; the trajectory
is then ``pos = P(u)``, ``vel = P'(u) u'`` and ``acc = P''(u) u'^2 + P'(u) u''``.

- ``uniform-scale`` (the paper, Eq. 10-12): u = t / k, one factor for the whole path. Erratum:
  acceleration scales with the square of time, so ``k_acc = sqrt(a_max_planned / a_limit)``;
  Eq. 10 as printed (no square root) violates the limit. :func:`uniform_scale_factor` offers
  the printed form only so that a test can show it fails.
- ``time-optimal``: the fastest traversal of the path with |v| <= v_max and |a| <= a_max
  (tangential and centripetal parts together), by a forward-backward pass in the phase plane
  (x = u'^2 over u), see :func:`phase_plane`.
- ``constant-speed``: the same pass with the speed capped at a set cruise speed, so the tool
  cruises at that speed, ramps at the acceleration limit at the ends and slows only where the
  curvature forces it (v^2 kappa <= a_max).

Limits apply to the Euclidean norms of TCP velocity and acceleration, or to each Cartesian axis
with ``per_axis=True`` (box constraints, as toppra expresses them).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numba import njit

from .errors import LimitError
from .spline import CatmullRom, _cubic_roots3, segment_max_speed

__all__ = ["Limits", "UniformScale", "PhasePlane", "uniform_scale_factor", "phase_plane"]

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


def uniform_scale_factor(spline: CatmullRom, limits: Limits, *, printed: bool = False):
    """The paper's time-scaling factor ``k`` (Eq. 10-11), with the exact path maxima.

    Args:
        spline: the path with its unscaled knot times.
        limits: the robot's limits.
        printed: use Eq. 10 as printed (``k_acc = a_max / a_r,max``), which violates the limit;
            the default is the correct ``k_acc = sqrt(a_max / a_r,max)``.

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
    return max(k_vel, k_acc), k_vel, k_acc


# ---- phase plane ---------------------------------------------------------------------------------


@njit(cache=True)
def _capacity(tk, nk, z, a, per_axis):
    """Admissible tangential acceleration [lo, hi] at speed^2 ``z`` where the unit tangent is
    ``tk`` and the curvature vector ``nk`` (|a_t tk + z nk| <= a, 2-norm or per axis)."""
    if not per_axis:
        kk = nk[0] * nk[0] + nk[1] * nk[1] + nk[2] * nk[2]
        c = np.sqrt(max(a * a - kk * z * z, 0.0))
        return -c, c
    lo, hi = -np.inf, np.inf
    for k in range(3):
        if abs(tk[k]) > 1e-12:
            y1, y2 = (-a - nk[k] * z) / tk[k], (a - nk[k] * z) / tk[k]
            lo = max(lo, min(y1, y2))
            hi = min(hi, max(y1, y2))
    return min(lo, 0.0), max(hi, 0.0)


@njit(cache=True)
def _scan(ds, ts, ns, te, ne, mvc, a, per_axis):
    """Largest speed^2 profile z on the grid with z <= mvc, at rest at both ends, whose
    tangential acceleration (z linear in arc length on each interval) stays admissible at both
    ends of every interval: the classic forward-backward (bidirectional) scan.

    ds: (M,) interval arc lengths; ts/ns, te/ne: (M, 3) unit tangent and curvature vector at
    each interval's start and end; mvc: (M+1,) speed^2 bound at the grid points.
    """
    m = len(ds)
    z = np.empty(m + 1)
    z[0] = 0.0
    for j in range(m):  # forward: accelerate as hard as allowed
        zj = z[j]
        if mvc[j + 1] <= zj:
            z[j + 1] = mvc[j + 1]
            continue
        _, hi = _capacity(ts[j], ns[j], zj, a, per_axis)
        q = zj + 2.0 * ds[j] * hi
        if not per_axis:  # the same limit at the interval's end, where z = q (implicit)
            kk = ne[j, 0] ** 2 + ne[j, 1] ** 2 + ne[j, 2] ** 2
            e = 1.0 + 4.0 * ds[j] ** 2 * kk
            q = min(q, (zj + 2.0 * ds[j] * np.sqrt(max(a * a * e - kk * zj * zj, 0.0))) / e)
        z[j + 1] = min(mvc[j + 1], q)
    z[m] = 0.0
    for j in range(m - 1, -1, -1):  # backward: decelerate as hard as allowed
        zn = z[j + 1]
        if z[j] <= zn:
            continue
        lo, _ = _capacity(te[j], ne[j], zn, a, per_axis)
        q = zn - 2.0 * ds[j] * lo
        if not per_axis:
            kk = ns[j, 0] ** 2 + ns[j, 1] ** 2 + ns[j, 2] ** 2
            e = 1.0 + 4.0 * ds[j] ** 2 * kk
            q = min(q, (zn + 2.0 * ds[j] * np.sqrt(max(a * a * e - kk * zn * zn, 0.0))) / e)
        z[j] = min(z[j], q)
    return z


@njit(cache=True)
def _accel_ratio_kernel(params, coeffs, x, w, a, per_axis):
    m = coeffs.shape[0]
    out = np.empty(m)
    roots = np.empty(3)
    A0, A1, A2 = np.empty(3), np.empty(3), np.empty(3)
    for j in range(m):
        h = params[j + 1] - params[j]
        # acc(tau) = A0 + A1 tau + A2 tau^2 on the interval (tau from its start)
        for i in range(3):
            c1, c2, c3 = coeffs[j, 1, i], 2.0 * coeffs[j, 2, i], coeffs[j, 3, i]
            A0[i] = c2 * x[j] + c1 * w[j]
            A1[i] = 3.0 * w[j] * c2 + 6.0 * c3 * x[j]
            A2[i] = 15.0 * w[j] * c3
        best = 0.0
        if per_axis:
            for i in range(3):
                best = max(best, abs(A0[i]), abs(A0[i] + h * (A1[i] + h * A2[i])))
                if A2[i] != 0.0:
                    tv = -A1[i] / (2.0 * A2[i])
                    if 0.0 < tv < h:
                        best = max(best, abs(A0[i] + tv * (A1[i] + tv * A2[i])))
        else:
            d00 = d01 = d02 = d11 = d12 = d22 = 0.0
            for i in range(3):
                d00 += A0[i] * A0[i]
                d01 += A0[i] * A1[i]
                d02 += A0[i] * A2[i]
                d11 += A1[i] * A1[i]
                d12 += A1[i] * A2[i]
                d22 += A2[i] * A2[i]
            # d|acc|^2/dtau / 2 = A0.A1 + (2 A0.A2 + A1.A1) tau + 3 A1.A2 tau^2 + 2 A2.A2 tau^3
            _cubic_roots3(2.0 * d22, 3.0 * d12, 2.0 * d02 + d11, d01, h, roots)
            for k in range(5):
                t = 0.0 if k == 0 else (h if k == 1 else roots[k - 2])
                q = 0.0
                for i in range(3):
                    e = A0[i] + t * (A1[i] + t * A2[i])
                    q += e * e
                best = max(best, q)
            best = np.sqrt(best)
        out[j] = best / a
    return out


def _accel_ratio(fine: CatmullRom, x: np.ndarray, w: np.ndarray, limits: Limits) -> np.ndarray:
    """(M,) exact max over each grid interval of |acceleration| / a_max for the profile (x, w)."""
    return _accel_ratio_kernel(fine.params, fine.coeffs, x, w, float(limits.a_max),
                               bool(limits.per_axis))


# Where the grid solution overshoots the acceleration limit between grid points by more than
# _REFINE_TOL, those intervals are halved and the profile solved again, at most _REFINE_ROUNDS
# times and up to _REFINE_GROWTH times the initial grid; what remains is removed by the stretch.
_REFINE_ROUNDS = 3
_REFINE_TOL = 1e-2
_REFINE_GROWTH = 4


_GAUSS4_X, _GAUSS4_W = np.polynomial.legendre.leggauss(4)


@njit(cache=True)
def _frame(d1, d2, scale, t_out, k_out):
    """Unit tangent and curvature vector from P', P'' into t_out, k_out; returns |P'| (0 where
    the path rests in u: then the tangent is P''/|P''|, the direction it leaves in)."""
    n1 = np.sqrt(d1[0] ** 2 + d1[1] ** 2 + d1[2] ** 2)
    if n1 > 1e-9 * scale:
        dot = 0.0
        for i in range(3):
            t_out[i] = d1[i] / n1
            dot += d2[i] * t_out[i]
        for i in range(3):
            k_out[i] = (d2[i] - dot * t_out[i]) / (n1 * n1)
        return n1
    n2 = np.sqrt(d2[0] ** 2 + d2[1] ** 2 + d2[2] ** 2)
    for i in range(3):
        t_out[i] = d2[i] / n2 if n2 > 0 else 0.0
        k_out[i] = 0.0
    return 0.0


@njit(cache=True)
def _curvature_bound(k, a, per_axis):
    """Largest speed^2 at which a constant speed keeps |a| <= a_max there (v^2 kappa <= a)."""
    if per_axis:
        kk = max(abs(k[0]), abs(k[1]), abs(k[2]))
    else:
        kk = np.sqrt(k[0] ** 2 + k[1] ** 2 + k[2] ** 2)
    return a / kk if kk > 0 else np.inf


@njit(cache=True)
def _profile_kernel(params, coeffs, v, a, per_axis, gx, gw):
    """The time-optimal x = u'^2 at the grid points and u'' per interval (see :func:`_profile`)."""
    m = coeffs.shape[0]
    du = np.empty(m)
    d1s, d2s, d1e, d2e = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3))
    scale = 1e-300
    for j in range(m):
        du[j] = params[j + 1] - params[j]
        h = du[j]
        for i in range(3):
            c1, c2, c3 = coeffs[j, 1, i], coeffs[j, 2, i], coeffs[j, 3, i]
            d1s[j, i] = c1
            d2s[j, i] = 2.0 * c2
            d1e[j, i] = c1 + h * (2.0 * c2 + 3.0 * h * c3)
            d2e[j, i] = 2.0 * c2 + 6.0 * h * c3
        scale = max(scale, np.sqrt(d1s[j, 0] ** 2 + d1s[j, 1] ** 2 + d1s[j, 2] ** 2))
    ts, ns, te, ne = np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3)), np.empty((m, 3))
    speed = np.empty(m + 1)
    pmax = np.empty(m)
    ds = np.empty(m)
    n2 = np.zeros(m + 1)
    roots = np.empty(3)
    for j in range(m):
        speed[j] = _frame(d1s[j], d2s[j], scale, ts[j], ns[j])
        end = _frame(d1e[j], d2e[j], scale, te[j], ne[j])
        if j == m - 1:
            speed[m] = end
        h = du[j]
        # the exact max over the interval of |P'| (norm: ends and roots of P'.P''; per axis:
        # ends and the vertex of each quadratic P'_k)
        best = 0.0
        if per_axis:
            for i in range(3):
                c1, c2, c3 = coeffs[j, 1, i], coeffs[j, 2, i], coeffs[j, 3, i]
                best = max(best, abs(c1), abs(d1e[j, i]))
                if c3 != 0.0:
                    tv = -c2 / (3.0 * c3)
                    if 0.0 < tv < h:
                        best = max(best, abs(c1 + tv * (2.0 * c2 + 3.0 * tv * c3)))
        else:
            best = segment_max_speed(coeffs[j], h, roots)
        pmax[j] = best
        # arc length by 4-point Gauss-Legendre (|P'| is the root of a quartic)
        acc = 0.0
        for g in range(gx.shape[0]):
            t = 0.5 * (gx[g] + 1.0) * h
            sq = 0.0
            for i in range(3):
                c1, c2, c3 = coeffs[j, 1, i], coeffs[j, 2, i], coeffs[j, 3, i]
                vv = c1 + t * (2.0 * c2 + 3.0 * t * c3)
                sq += vv * vv
            acc += gw[g] * np.sqrt(sq)
        ds[j] = 0.5 * h * acc
        # |P''| bound at both ends, for the points where the path rests in u
        if per_axis:
            ns2 = max(abs(d2s[j, 0]), abs(d2s[j, 1]), abs(d2s[j, 2]))
            ne2 = max(abs(d2e[j, 0]), abs(d2e[j, 1]), abs(d2e[j, 2]))
        else:
            ns2 = np.sqrt(d2s[j, 0] ** 2 + d2s[j, 1] ** 2 + d2s[j, 2] ** 2)
            ne2 = np.sqrt(d2e[j, 0] ** 2 + d2e[j, 1] ** 2 + d2e[j, 2] ** 2)
        n2[j] = max(n2[j], ns2)
        n2[j + 1] = max(n2[j + 1], ne2)
    # speed^2 bound at the grid points: v with the exact max of |P'| over both neighbours, and
    # the curvature bound from both sides
    mvc = np.empty(m + 1)
    x_v = np.empty(m + 1)
    for j in range(m + 1):
        pm = max(pmax[max(j - 1, 0)], pmax[min(j, m - 1)])
        x_v[j] = (v / pm) ** 2 if pm > 0 else np.inf
        mvc[j] = speed[j] ** 2 * x_v[j]
        if j < m:
            mvc[j] = min(mvc[j], _curvature_bound(ns[j], a, per_axis))
        if j > 0:
            mvc[j] = min(mvc[j], _curvature_bound(ne[j - 1], a, per_axis))
    z = _scan(ds, ts, ns, te, ne, mvc, a, per_axis)
    # back to x = u'^2; where P' = 0 (open ends, hairpins) the speed is 0 and x is bounded by
    # |P'' x| <= a instead
    x = np.empty(m + 1)
    for j in range(m + 1):
        if speed[j] > 0:
            x[j] = z[j] / speed[j] ** 2
        else:
            x[j] = min(a / n2[j] if n2[j] > 0 else np.inf, x_v[j])
    w = np.empty(m)
    for j in range(m):
        w[j] = (x[j + 1] - x[j]) / (2.0 * du[j])
    return x, w


def _profile(fine: CatmullRom, limits: Limits) -> tuple[np.ndarray, np.ndarray]:
    """The time-optimal x = u'^2 at the grid points ``fine.params`` and u'' per interval.

    One compiled pass over the grid: the interval geometry (tangent, curvature vector, exact
    max speed, arc length), the speed^2 bounds, the forward-backward scan and the way back to
    x. (The same in numpy took ~5 ms for 2000 intervals, mostly per-call overhead.)
    """
    x, w = _profile_kernel(fine.params, fine.coeffs, float(limits.v_max), float(limits.a_max),
                           bool(limits.per_axis), _GAUSS4_X, _GAUSS4_W)
    if not np.all(np.isfinite(x)):
        bad = int(np.flatnonzero(~np.isfinite(x))[0])
        raise LimitError(f"no finite speed bound at path parameter u = {fine.params[bad]:.6g}")
    return x, w


def phase_plane(spline: CatmullRom, limits: Limits, *, rest: bool = True,
                grid: int = 2000) -> PhasePlane:
    """Time-optimal timing along ``spline`` under ``limits`` (forward-backward phase plane).

    The path parameter range is split into about ``grid`` intervals (at least 4 per segment,
    never across a knot, where P'' jumps). A forward-backward scan over arc length finds the
    largest speed profile with |v| <= v_max and |a_t e_t + v^2 kappa| <= a_max (tangential and
    centripetal parts; per axis with ``per_axis``), at rest at both ends. Per-axis limits use
    the speed bound at which a constant speed is admissible, which keeps the scan exact.

    The profile becomes a law with u'' constant on each interval (u'^2 linear in u), so
    everything inside an interval is a polynomial. The speed limit then holds everywhere by
    construction (u'^2 at a grid point is bounded with the exact maximum of |P'| over both
    neighbouring intervals); for acceleration the exact maximum inside every interval is
    computed, intervals overshooting by more than 1 % are halved and the profile solved again
    (a few rounds at most), and what overshoot remains is removed by slowing the whole law by
    the needed factor (``stretch``, 1.002-1.005 on the paper's tasks): the limits hold
    everywhere, not only at grid points.

    Args:
        spline: the geometric path.
        limits: speed and acceleration limits (norms, or per axis).
        rest: start and stop at rest. Always true here: open splines have P' = 0 at their
            ends, periodic ones are brought to rest at the seam.
        grid: about how many grid intervals to use.

    Raises:
        LimitError: the path cannot be traversed (no admissible speed somewhere inside).
    """
    if not rest:
        raise LimitError("phase-plane laws always start and stop at rest", "rest")
    h = np.diff(spline.params)
    breaks = spline.breaks(np.maximum(4, np.ceil(grid * h / h.sum())).astype(np.int64))
    budget = _REFINE_GROWTH * len(breaks)
    for round_ in range(_REFINE_ROUNDS + 1):
        fine = spline.refine(breaks)
        x, w = _profile(fine, limits)
        ratio = _accel_ratio(fine, x, w, limits)
        bad = np.flatnonzero(ratio > 1.0 + _REFINE_TOL)
        if len(bad) == 0 or round_ == _REFINE_ROUNDS or len(breaks) + len(bad) > budget:
            break
        # halve the intervals where the grid solution overshoots between its points
        breaks = np.sort(np.concatenate([breaks, breaks[bad] + 0.5 * np.diff(breaks)[bad]]))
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
    if stretch > 1.01:
        logger.warning("phase-plane grid too coarse: slowed by %.4f to hold the limits", stretch)
    return PhasePlane(fine.params, t, ud, w, stretch)
