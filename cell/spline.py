"""Barry–Goldman Catmull-Rom geometry through knots, with its exact derivative maxima.

The paper's Eq. 5 is the Barry–Goldman pyramid of linear interpolations over the knot times
``u_{i+1} = u_i + |P_{i+1} - P_i|**beta`` (Eq. 4). On each segment the pyramid is a cubic
polynomial; this module stores it as coefficients in the local parameter ``tau = u - u_i``::

    P(u) = c0 + c1 tau + c2 tau^2 + c3 tau^3,      u_i <= u <= u_{i+1}

which gives the paper's analytic velocity and acceleration (Eq. 6-7) by differentiation and
makes evaluating 10^6 samples a single vectorised pass. The cubic equals the pyramid exactly: it
is the Hermite cubic with the pyramid's end tangents (the tests check it against Eq. 5-7
evaluated literally). Note the paper's printed Eq. 5 has a typo: its second weight's
denominator must be ``t2 - t1``, not ``t2 - t0``.

End conditions (Eq. 8-9): an open spline uses the virtual control points ``P_0 = P_2`` and
``P_{n+1} = P_{n-1}``, so its velocity is zero at both ends for every beta. A periodic spline
(``periodic=True``) wraps the control points, so the loop is C1 at the seam.

Lengths are in mm. The parameter ``u`` is the paper's unscaled knot time (its unit is mm**beta;
a timing law of :mod:`cell.timing` turns it into seconds).
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np
from numba import config as _numba_config
from numba import njit, prange

if "NUMBA_THREADING_LAYER" not in os.environ:  # an old TBB (open3d ships one) only warns: skip it
    _numba_config.THREADING_LAYER_PRIORITY = ["omp", "workqueue", "tbb"]

__all__ = ["CatmullRom", "knot_parameters", "real_roots_cubic", "eval_timed"]


def knot_parameters(points: np.ndarray, beta: float) -> np.ndarray:
    """Knot times of Eq. 4 for consecutive points: (n,) array starting at 0.

    Args:
        points: (n, 3) positions in mm (for a periodic loop, pass the first point again at the end).
        beta: 0 uniform, 0.5 centripetal, 1 chordal.
    """
    d = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return np.concatenate([[0.0], np.cumsum(d**beta)])


@dataclass(frozen=True, eq=False)
class CatmullRom:
    """A Catmull-Rom spline (Barry–Goldman, non-uniform) through knots.

    Attributes:
        knots: (n, 3) knot positions in mm, in the order they are passed.
        params: (s + 1,) parameter at each segment boundary (u_0 = 0); knot i is at params[i]
            (for a periodic spline, params[s] closes the loop back at knot 0).
        coeffs: (s, 4, 3) polynomial coefficients of each segment in tau = u - params[i].
        periodic: whether the spline is a closed C1 loop.
        beta: the knot-time exponent used.
    """

    knots: np.ndarray
    params: np.ndarray
    coeffs: np.ndarray
    periodic: bool
    beta: float

    @classmethod
    def through(cls, knots: np.ndarray, beta: float = 1.0, periodic: bool = False) -> CatmullRom:
        """Build the spline through (n, 3) knots (validated by the caller: n >= 2, distinct
        consecutive knots, n >= 3 when periodic)."""
        knots = np.asarray(knots, dtype=float)
        n = len(knots)
        if periodic:
            # control points wrap around: ..., K[n-1] | K[0] ... K[n-1] K[0] | K[1]
            ext = np.concatenate([knots[-1:], knots, knots[:2]])
        else:
            # virtual control points of Eq. 8-9: P0 = P2 and P(n+1) = P(n-1)
            ext = np.concatenate([knots[1:2], knots, knots[-2:-1]])
        nseg = n if periodic else n - 1
        params, coeffs = _barry_goldman(ext, float(beta), nseg)
        return cls(knots, params, coeffs, bool(periodic), float(beta))

    # -- evaluation ---------------------------------------------------------------------------
    @property
    def n_segments(self) -> int:
        """Number of cubic segments."""
        return len(self.coeffs)

    @property
    def length_param(self) -> float:
        """Total parameter range ``params[-1] - params[0]``."""
        return float(self.params[-1] - self.params[0])

    def locate(self, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Segment index (clipped to the valid range) and local tau for parameters ``u``."""
        u = np.asarray(u, dtype=float)
        i = np.searchsorted(self.params, u, side="right") - 1
        np.clip(i, 0, self.n_segments - 1, out=i)
        return i, u - self.params[i]

    def evaluate(self, u: np.ndarray, order: int = 2) -> tuple[np.ndarray, ...]:
        """Position and derivatives with respect to ``u`` at parameters ``u``.

        Args:
            u: (N,) parameters in [params[0], params[-1]] (outside, the end segments extend).
            order: highest derivative returned (0, 1 or 2).

        Returns:
            ``order + 1`` arrays of shape (N, 3): P(u), P'(u), P''(u) in mm, mm/u, mm/u^2.
        """
        u = np.ascontiguousarray(u, dtype=float).reshape(-1)
        one = np.ones(1)
        p, d1, d2 = eval_timed(self.params, self.coeffs, u, one, np.zeros(1))
        return (p, d1, d2)[: order + 1]

    def __call__(self, u: np.ndarray) -> np.ndarray:
        """Position (N, 3) in mm at parameters ``u``."""
        return self.evaluate(u, order=0)[0]

    # -- exact maxima ---------------------------------------------------------------------------
    def max_speed_per_segment(self) -> np.ndarray:
        """(s,) exact maximum of |P'(u)| over each segment.

        |P'|^2 is a quartic in tau; its maxima lie at the segment ends or at real roots of
        d|P'|^2/dtau = 2 P'.P'' (a cubic), found in closed form.
        """
        return _max_speed(self.params, self.coeffs)

    def max_acceleration_per_segment(self) -> np.ndarray:
        """(s,) exact maximum of |P''(u)| over each segment.

        P'' is linear in tau, so |P''|^2 is a convex quadratic: its maximum is at an end.
        """
        return _max_acceleration(self.params, self.coeffs)

    def max_abs_axis_speed_per_segment(self) -> np.ndarray:
        """(s, 3) exact maximum of |P'_k(u)| per segment and axis (P'_k is a quadratic)."""
        c1, c2, c3 = self.coeffs[:, 1], self.coeffs[:, 2], self.coeffs[:, 3]
        h = np.diff(self.params)[:, None]
        with np.errstate(divide="ignore", invalid="ignore"):
            tv = np.where(np.abs(c3) > 0, -c2 / (3.0 * c3), 0.0)
        tv = np.clip(tv, 0.0, h)
        vals = [c1 + t * (2.0 * c2 + 3.0 * t * c3) for t in (0.0 * h, h, tv)]
        return np.max(np.abs(np.stack(vals)), axis=0)

    def max_abs_axis_acceleration_per_segment(self) -> np.ndarray:
        """(s, 3) exact maximum of |P''_k(u)| per segment and axis (linear: at an end)."""
        c2, c3 = self.coeffs[:, 2], self.coeffs[:, 3]
        h = np.diff(self.params)[:, None]
        return np.maximum(np.abs(2.0 * c2), np.abs(2.0 * c2 + 6.0 * h * c3))

    def refine(self, breaks: np.ndarray) -> CatmullRom:
        """The same curve as a piecewise cubic over finer breakpoints.

        Args:
            breaks: (m + 1,) sorted parameters containing every ``params`` value, so that no
                interval straddles a knot.

        Returns:
            A spline whose ``params`` are ``breaks`` and whose ``coeffs`` are the segment
            polynomials re-expanded about each interval's start; ``knots`` is unchanged.
        """
        breaks = np.asarray(breaks, dtype=float)
        seg, t0 = self.locate(breaks[:-1])
        t0 = t0[:, None]
        c0, c1, c2, c3 = (self.coeffs[seg, k] for k in range(4))
        coeffs = np.stack([c0 + t0 * (c1 + t0 * (c2 + t0 * c3)),
                           c1 + t0 * (2.0 * c2 + 3.0 * t0 * c3),
                           c2 + 3.0 * t0 * c3,
                           c3], axis=1)
        return CatmullRom(self.knots, breaks, coeffs, self.periodic, self.beta)

    def breaks(self, counts: np.ndarray) -> np.ndarray:
        """Breakpoints splitting segment i into ``counts[i]`` equal parameter intervals."""
        counts = np.asarray(counts, dtype=np.int64)
        seg = np.repeat(np.arange(self.n_segments), counts)
        first = np.concatenate([[0], np.cumsum(counts)[:-1]])
        frac = (np.arange(len(seg)) - first[seg]) / counts[seg]
        return np.concatenate([self.params[seg] + frac * np.diff(self.params)[seg], self.params[-1:]])

    def knot_phase(self, u: np.ndarray) -> np.ndarray:
        """Fractional knot index at parameters ``u``: i + (u - u_i)/(u_{i+1} - u_i)."""
        i, tau = self.locate(u)
        return i + tau / np.diff(self.params)[i]

    def arc_length(self, nodes: int = 8) -> np.ndarray:
        """(s,) arc length of each segment in mm (Gauss-Legendre quadrature, ``nodes`` points;
        the speed is the square root of a quartic, so 8 nodes are accurate to ~1e-9 relative)."""
        x, w = np.polynomial.legendre.leggauss(nodes)
        h = np.diff(self.params)
        tau = 0.5 * (x[None, :] + 1.0) * h[:, None]  # (s, nodes)
        c1, c2, c3 = (self.coeffs[:, k][:, None] for k in (1, 2, 3))
        v = c1 + tau[..., None] * (2.0 * c2 + 3.0 * tau[..., None] * c3)
        return 0.5 * h * (np.linalg.norm(v, axis=2) @ w)


@njit(cache=True)
def _cubic_value(a, b, c, d, t):
    return ((a * t + b) * t + c) * t + d


@njit(cache=True)
def real_roots_cubic(coef, upper):
    """Real roots in [0, upper] of many cubics ``a t^3 + b t^2 + c t + d``.

    Args:
        coef: (m, 4) coefficients (a, b, c, d) per cubic.
        upper: (m,) right end of each search interval (the left end is 0).

    Returns:
        (m, 3) roots clipped to [0, upper]; slots without a root hold 0 (a harmless candidate:
        callers evaluate every candidate and keep the best). Near-degenerate cubics (a ~ 0) are
        solved as quadratics or linears. Each root is polished by Newton steps where that lowers
        the residual.
    """
    m = coef.shape[0]
    out = np.zeros((m, 3))
    for i in range(m):
        _cubic_roots3(coef[i, 0], coef[i, 1], coef[i, 2], coef[i, 3], upper[i], out[i])
    return out


@njit(cache=True)
def _cubic_roots3(a, b, c, d, hi, out):
    """The real roots in [0, hi] of a t^3 + b t^2 + c t + d into out[0:3] (0 where none), as
    :func:`real_roots_cubic` for one cubic, without allocating (the segment loops call it)."""
    scale = abs(a) * hi**3 + abs(b) * hi**2 + abs(c) * hi + abs(d)
    out[0] = out[1] = out[2] = 0.0
    if abs(a) * hi**3 > 1e-12 * scale:
        sh = b / (3.0 * a)
        p = c / a - b * b / (3.0 * a * a)
        q = 2.0 * b**3 / (27.0 * a**3) - b * c / (3.0 * a * a) + d / a
        disc = (q / 2.0) ** 2 + (p / 3.0) ** 3
        if disc > 0:
            sq = np.sqrt(disc)
            out[0] = out[1] = out[2] = np.cbrt(-q / 2.0 + sq) + np.cbrt(-q / 2.0 - sq) - sh
        else:
            rr = np.sqrt(max(-p / 3.0, 0.0))
            arg = -q / (2.0 * rr**3) if rr > 0 else 0.0
            phi = np.arccos(min(1.0, max(-1.0, arg))) / 3.0
            for k in range(3):
                out[k] = 2.0 * rr * np.cos(phi - 2.0 * np.pi * k / 3.0) - sh
    elif b != 0.0:
        dq = np.sqrt(max(c * c - 4.0 * b * d, 0.0))
        out[0] = (-c + dq) / (2.0 * b)
        out[1] = out[2] = (-c - dq) / (2.0 * b)
    elif c != 0.0:
        out[0] = out[1] = out[2] = -d / c
    for k in range(3):
        t = out[k] if np.isfinite(out[k]) else 0.0
        f = _cubic_value(a, b, c, d, t)
        for _ in range(2):  # Newton polish where it lowers the residual
            fp = (3.0 * a * t + 2.0 * b) * t + c
            if fp == 0.0:
                break
            tn = t - f / fp
            fn = _cubic_value(a, b, c, d, tn)
            if not (abs(fn) < abs(f)):
                break
            t, f = tn, fn
        out[k] = min(max(t, 0.0), hi)


@njit(cache=True)
def segment_max_speed(c, h, roots):
    """Exact max of |P'(tau)| over [0, h] for one cubic segment ``c`` (4, 3): the ends and the
    real roots of P'.P'' (``roots``: scratch of shape (3,))."""
    # P'.P''/2 = c1.c2 + (3 c1.c3 + 2 c2.c2) tau + 9 c2.c3 tau^2 + 9 c3.c3 tau^3, from the
    # Gram entries of c1, c2, c3
    c11 = c12 = c13 = c22 = c23 = c33 = 0.0
    for d in range(3):
        x1, x2, x3 = c[1, d], c[2, d], c[3, d]
        c11 += x1 * x1
        c12 += x1 * x2
        c13 += x1 * x3
        c22 += x2 * x2
        c23 += x2 * x3
        c33 += x3 * x3
    _cubic_roots3(9.0 * c33, 9.0 * c23, 3.0 * c13 + 2.0 * c22, c12, h, roots)
    best = 0.0
    for k in range(5):
        t = 0.0 if k == 0 else (h if k == 1 else roots[k - 2])
        p, q, r = 1.0, 2.0 * t, 3.0 * t * t  # |p c1 + q c2 + r c3|^2
        best = max(best, p * p * c11 + q * q * c22 + r * r * c33
                   + 2.0 * (p * q * c12 + p * r * c13 + q * r * c23))
    return np.sqrt(max(best, 0.0))


@njit(cache=True)
def _max_speed(params, coeffs):
    """Exact max of |P'| per segment (compiled, one pass)."""
    s = coeffs.shape[0]
    out = np.empty(s)
    roots = np.empty(3)
    for i in range(s):
        out[i] = segment_max_speed(coeffs[i], params[i + 1] - params[i], roots)
    return out


@njit(cache=True)
def _barry_goldman(ext, beta, nseg):
    """Segment parameters and cubic coefficients of the Catmull-Rom through control points.

    ``ext`` holds the knots with one control point before and two after (virtual or wrapped).
    Knot times follow Eq. 4, ``u_{j+1} = u_j + |P_{j+1} - P_j|^beta``, shifted so that the first
    knot is at 0. The Barry-Goldman pyramid's tangent at control point j is

        m_j = (P_j - P_{j-1})/h_{j-1} - (P_{j+1} - P_{j-1})/(h_{j-1} + h_j) + (P_{j+1} - P_j)/h_j

    and each segment is the Hermite cubic with those end tangents (equal to the pyramid, Eq. 5).
    Compiled: for the 5 to 10,000 knots the planner sees, numpy's per-call cost dominated.
    """
    m = ext.shape[0]
    h = np.empty(m - 1)
    for j in range(m - 1):
        d2 = 0.0
        for d in range(3):
            x = ext[j + 1, d] - ext[j, d]
            d2 += x * x
        h[j] = np.sqrt(d2) ** beta
    params = np.empty(nseg + 1)
    params[0] = 0.0
    for j in range(nseg):
        params[j + 1] = params[j] + h[j + 1]
    tang = np.empty((nseg + 1, 3))
    for j in range(nseg + 1):  # tangent at control point j + 1
        ha, hb = h[j], h[j + 1]
        for d in range(3):
            tang[j, d] = ((ext[j + 1, d] - ext[j, d]) / ha - (ext[j + 2, d] - ext[j, d]) / (ha + hb)
                          + (ext[j + 2, d] - ext[j + 1, d]) / hb)
    coeffs = np.empty((nseg, 4, 3))
    for i in range(nseg):
        hs = h[i + 1]
        for d in range(3):
            p0, p1 = ext[i + 1, d], ext[i + 2, d]
            m0, m1 = tang[i, d], tang[i + 1, d]
            delta = (p1 - p0) / hs
            coeffs[i, 0, d] = p0
            coeffs[i, 1, d] = m0
            coeffs[i, 2, d] = (3.0 * delta - 2.0 * m0 - m1) / hs
            coeffs[i, 3, d] = (m0 + m1 - 2.0 * delta) / (hs * hs)
    return params, coeffs


@njit(cache=True)
def _max_acceleration(params, coeffs):
    """max(|P''(0)|, |P''(h)|) per segment (compiled: numpy's per-call cost dominated)."""
    s = coeffs.shape[0]
    out = np.empty(s)
    for i in range(s):
        h = params[i + 1] - params[i]
        a0 = a1 = 0.0
        for d in range(3):
            x = 2.0 * coeffs[i, 2, d]
            y = x + 6.0 * h * coeffs[i, 3, d]
            a0 += x * x
            a1 += y * y
        out[i] = np.sqrt(max(a0, a1))
    return out


@njit(cache=True)
def _eval_range(params, coeffs, u, ud, udd, pos, vel, acc, k0, k1):
    """Fill samples k0..k1-1 (see :func:`eval_timed`)."""
    s = coeffs.shape[0]
    bud = ud.shape[0] == 1
    budd = udd.shape[0] == 1
    i = min(max(np.searchsorted(params, u[k0], side="right") - 1, 0), s - 1) if k1 > k0 else 0
    for k in range(k0, k1):
        uk = u[k]
        if uk < params[i]:  # not sorted: bisect
            i = min(max(np.searchsorted(params, uk, side="right") - 1, 0), s - 1)
        while i < s - 1 and uk >= params[i + 1]:
            i += 1
        t = uk - params[i]
        g = ud[0] if bud else ud[k]
        w = udd[0] if budd else udd[k]
        g2 = g * g
        for d in range(3):
            c1 = coeffs[i, 1, d]
            c2 = coeffs[i, 2, d]
            c3 = coeffs[i, 3, d]
            pos[k, d] = coeffs[i, 0, d] + t * (c1 + t * (c2 + t * c3))
            dp = c1 + t * (2.0 * c2 + 3.0 * t * c3)
            vel[k, d] = dp * g
            acc[k, d] = (2.0 * c2 + 6.0 * t * c3) * g2 + dp * w


@njit(cache=True)
def _eval_serial(params, coeffs, u, ud, udd, pos, vel, acc):
    _eval_range(params, coeffs, u, ud, udd, pos, vel, acc, 0, u.shape[0])


@njit(cache=True, parallel=True)
def _eval_parallel(params, coeffs, u, ud, udd, pos, vel, acc):
    n = u.shape[0]
    chunks = 64
    for c in prange(chunks):
        _eval_range(params, coeffs, u, ud, udd, pos, vel, acc, n * c // chunks, n * (c + 1) // chunks)


_PARALLEL_FROM = 200_000  # samples; below this, starting threads costs more than it saves


def eval_timed(params, coeffs, u, ud, udd):
    """Position, velocity and acceleration of a piecewise cubic under a timing law.

    For each sample k: ``pos = P(u_k)``, ``vel = P'(u_k) ud_k``,
    ``acc = P''(u_k) ud_k^2 + P'(u_k) udd_k``. ``ud`` and ``udd`` may have length 1 (broadcast).
    A compiled loop that walks the segments when ``u`` is sorted (O(N + s)) and bisects
    otherwise, on all cores from 200 k samples: numpy's per-call overhead dominated the
    vectorised form (see benchmarks/bench_planner.py).

    Args:
        params: (s + 1,) segment boundaries; coeffs: (s, 4, 3) segment polynomials.
        u, ud, udd: (N,) parameter and its first two time derivatives.

    Returns:
        (pos, vel, acc), each (N, 3).
    """
    u = np.ascontiguousarray(u, dtype=float)
    n = len(u)
    pos, vel, acc = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    kernel = _eval_parallel if n >= _PARALLEL_FROM else _eval_serial
    kernel(params, coeffs, u, np.ascontiguousarray(ud, dtype=float),
           np.ascontiguousarray(udd, dtype=float), pos, vel, acc)
    return pos, vel, acc
