"""Barry–Goldman Catmull-Rom geometry through knots, with its exact derivative maxima.

The paper's Eq. 5 is the Barry–Goldman pyramid of linear interpolations over the knot times
``u_{i+1} = u_i + |P_{i+1} - P_i|**beta`` (Eq. 4). On each segment the pyramid is a cubic
polynomial; this module stores it as coefficients in the local parameter ``tau = u - u_i``::

    P(u) = c0 + c1 tau + c2 tau^2 + c3 tau^3,      u_i <= u <= u_{i+1}

which gives the paper's analytic velocity and acceleration (Eq. 6-7) by differentiation and
makes evaluating 10^6 samples a single vectorised pass. The third derivative ``6 c3`` is constant
on a segment; the curve is only C1, so its second derivative steps at the knots
(:meth:`CatmullRom.second_derivative_jumps`): under any timing law the jerk is finite inside the
segments and a Dirac at the knots, of weight the acceleration's step there. The cubic equals
the pyramid exactly: it is the Hermite cubic with the pyramid's end tangents (the tests check it
against Eq. 5-7 evaluated literally). Note the paper's printed Eq. 5 has a typo: its second weight's
denominator must be ``t2 - t1``, not ``t2 - t0``.

End conditions (Eq. 8-9): an open spline uses the virtual control points ``P_0 = P_2`` and
``P_{n+1} = P_{n-1}``, so its velocity is zero at both ends for every beta. A periodic spline
(``periodic=True``) wraps the control points, so the loop is C1 at the seam.

Lengths are in mm. The parameter ``u`` is the paper's unscaled knot time (its unit is mm**beta;
a timing law of :mod:`cell.timing` turns it into seconds).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["CatmullRom", "knot_parameters", "real_roots_cubic", "max_speed", "eval_timed",
           "eval_jerk"]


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
        p, d1, d2 = eval_timed(self.params, self.coeffs, u, np.ones(1), np.zeros(1))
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
        return max_speed(self.params, self.coeffs)

    def max_acceleration_per_segment(self) -> np.ndarray:
        """(s,) exact maximum of |P''(u)| over each segment.

        P'' is linear in tau, so |P''|^2 is a convex quadratic: its maximum is at an end.
        """
        c2, c3 = self.coeffs[:, 2], self.coeffs[:, 3]
        a0 = 2.0 * c2
        a1 = a0 + 6.0 * np.diff(self.params)[:, None] * c3
        return np.sqrt(np.maximum(np.sum(a0 * a0, axis=1), np.sum(a1 * a1, axis=1)))

    def max_third_derivative_per_segment(self) -> np.ndarray:
        """(s,) the norm of the third derivative on each segment (constant there: 6 |c3|)."""
        return 6.0 * np.linalg.norm(self.coeffs[:, 3], axis=1)

    def second_derivative_jumps(self) -> np.ndarray:
        """The step of the second derivative, right minus left limit, at each interior knot:
        (s - 1, 3) in mm/u^2, or (s, 3) for a periodic spline (the last row is the seam). C1
        continuity keeps the first derivative continuous at a knot; the second is not."""
        h = np.diff(self.params)[:, None]
        end = 2.0 * self.coeffs[:, 2] + 6.0 * h * self.coeffs[:, 3]  # P'' at each segment's end
        start = 2.0 * self.coeffs[:, 2]
        if self.periodic:
            return np.roll(start, -1, axis=0) - end
        return start[1:] - end[:-1]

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


def real_roots_cubic(coef, upper) -> np.ndarray:
    """Real roots in [0, upper] of many cubics ``a t^3 + b t^2 + c t + d``, in closed form.

    Args:
        coef: (m, 4) coefficients (a, b, c, d) per cubic.
        upper: (m,) right end of each search interval (the left end is 0).

    Returns:
        (m, 3) roots clipped to [0, upper]; slots without a root hold 0 (a harmless candidate:
        callers evaluate every candidate and keep the best). Near-degenerate cubics (a ~ 0) are
        solved as quadratics or linears. Each root is polished by Newton steps where that lowers
        the residual.
    """
    a, b, c, d = np.asarray(coef, dtype=float).T.copy()
    hi = np.asarray(upper, dtype=float)
    t = np.zeros((len(a), 3))
    # powers as products: np.power with an exponent of 3 costs ~40x a multiplication
    ah3 = np.abs(a) * (hi * hi * hi)
    cubic = ah3 > 1e-12 * (ah3 + np.abs(b) * (hi * hi) + np.abs(c) * hi + np.abs(d))
    if cubic.any():
        A, B, C, D = a[cubic], b[cubic], c[cubic], d[cubic]
        sh = B / (3.0 * A)
        p = C / A - B * B / (3.0 * A * A)
        q = 2.0 * (B * B * B) / (27.0 * (A * A * A)) - B * C / (3.0 * A * A) + D / A
        p3 = p / 3.0
        disc = (q / 2.0) ** 2 + p3 * p3 * p3
        r = np.empty((len(A), 3))
        one = disc > 0  # one real root (Cardano), else three (trigonometric form)
        sq = np.sqrt(disc[one])
        r[one] = (np.cbrt(-q[one] / 2.0 + sq) + np.cbrt(-q[one] / 2.0 - sq) - sh[one])[:, None]
        rr = np.sqrt(np.maximum(-p[~one] / 3.0, 0.0))
        arg = np.divide(-q[~one], 2.0 * (rr * rr * rr), out=np.zeros_like(rr), where=rr > 0)
        phi = np.arccos(np.clip(arg, -1.0, 1.0)) / 3.0
        r[~one] = 2.0 * rr[:, None] * np.cos(phi[:, None] - 2.0 * np.pi / 3.0 * np.arange(3)) \
            - sh[~one, None]
        t[cubic] = r
    quad = ~cubic & (b != 0.0)
    bq, cq = b[quad], c[quad]
    dq = np.sqrt(np.maximum(cq * cq - 4.0 * bq * d[quad], 0.0))
    t[quad] = np.column_stack([(-cq + dq) / (2.0 * bq), (-cq - dq) / (2.0 * bq), (-cq - dq) / (2.0 * bq)])
    lin = ~cubic & (b == 0.0) & (c != 0.0)
    t[lin] = (-d[lin] / c[lin])[:, None]
    t[~np.isfinite(t)] = 0.0
    a, b, c, d = a[:, None], b[:, None], c[:, None], d[:, None]
    f = ((a * t + b) * t + c) * t + d
    polish = np.ones(t.shape, dtype=bool)
    for _ in range(2):  # Newton polish, for as long as it lowers the residual
        fp = (3.0 * a * t + 2.0 * b) * t + c
        polish &= fp != 0.0
        tn = t - np.divide(f, fp, out=np.zeros_like(f), where=polish)
        fn = ((a * tn + b) * tn + c) * tn + d
        polish &= np.abs(fn) < np.abs(f)
        t, f = np.where(polish, tn, t), np.where(polish, fn, f)
    return np.minimum(np.maximum(t, 0.0), hi[:, None])


def max_speed(params: np.ndarray, coeffs: np.ndarray) -> np.ndarray:
    """(s,) exact max of |P'(tau)| over each segment [0, h] of a piecewise cubic.

    The maximum is at an end or at a real root of P'.P'' (a cubic), found in closed form.

    Args:
        params: (s + 1,) segment boundaries; coeffs: (s, 4, 3) segment polynomials.
    """
    c1, c2, c3 = coeffs[:, 1], coeffs[:, 2], coeffs[:, 3]
    g11, g12, g13, g22, g23, g33 = (np.einsum("ij,ij->i", x, y) for x, y in
                                    ((c1, c1), (c1, c2), (c1, c3), (c2, c2), (c2, c3), (c3, c3)))
    h = np.diff(params)
    # P'.P''/2 = c1.c2 + (3 c1.c3 + 2 c2.c2) tau + 9 c2.c3 tau^2 + 9 c3.c3 tau^3
    roots = real_roots_cubic(np.column_stack([9.0 * g33, 9.0 * g23, 3.0 * g13 + 2.0 * g22, g12]), h)
    t = np.column_stack([np.zeros_like(h), h, roots])  # (s, 5) candidates
    q, r = 2.0 * t, 3.0 * t * t  # |c1 + q c2 + r c3|^2 at each candidate
    sq = (g11[:, None] + q * q * g22[:, None] + r * r * g33[:, None]
          + 2.0 * (q * g12[:, None] + r * g13[:, None] + q * r * g23[:, None]))
    return np.sqrt(np.maximum(sq.max(axis=1), 0.0))


def _barry_goldman(ext: np.ndarray, beta: float, nseg: int) -> tuple[np.ndarray, np.ndarray]:
    """Segment parameters and cubic coefficients of the Catmull-Rom through control points.

    ``ext`` holds the knots with one control point before and two after (virtual or wrapped).
    Knot times follow Eq. 4, ``u_{j+1} = u_j + |P_{j+1} - P_j|^beta``, shifted so that the first
    knot is at 0. The Barry-Goldman pyramid's tangent at control point j is

        m_j = (P_j - P_{j-1})/h_{j-1} - (P_{j+1} - P_{j-1})/(h_{j-1} + h_j) + (P_{j+1} - P_j)/h_j

    and each segment is the Hermite cubic with those end tangents (equal to the pyramid, Eq. 5;
    scipy's ``CubicHermiteSpline`` with these tangents gives the same cubic, see the tests; the
    dozen numpy lines here avoid importing scipy.interpolate, ~0.25 s per process).
    """
    h = np.sqrt(np.sum(np.diff(ext, axis=0) ** 2, axis=1)) ** beta  # (m - 1,)
    params = np.concatenate([[0.0], np.cumsum(h[1:nseg + 1])])
    ha, hb = h[:nseg + 1, None], h[1:nseg + 2, None]
    p0, p1, p2 = ext[:nseg + 1], ext[1:nseg + 2], ext[2:nseg + 3]
    tang = (p1 - p0) / ha - (p2 - p0) / (ha + hb) + (p2 - p1) / hb  # at control points 1..nseg+1
    hs = h[1:nseg + 1, None]
    m0, m1 = tang[:-1], tang[1:]
    delta = (p2[:-1] - p1[:-1]) / hs
    coeffs = np.stack([p1[:-1], m0, (3.0 * delta - 2.0 * m0 - m1) / hs,
                       (m0 + m1 - 2.0 * delta) / (hs * hs)], axis=1)
    return params, coeffs


def eval_jerk(params, coeffs, u, ud, udd) -> np.ndarray:
    """Jerk of a piecewise cubic under a timing law whose u'' is piecewise constant.

    ``jerk = P3(u) ud^3 + 3 P2(u) ud udd`` (P2, P3 the second and third derivatives in u; the
    ``P'(u) u'''`` term is zero between the law's break points). At the law's breaks and at the
    knots the acceleration steps, a Dirac in the jerk that is left out here (see
    :meth:`CatmullRom.second_derivative_jumps`); at a knot the segment after it is used (the
    jerk's right limit).

    Args:
        params: (s + 1,) segment boundaries; coeffs: (s, 4, 3) segment polynomials.
        u, ud, udd: (N,) parameter and its first two time derivatives (``ud``, ``udd`` may have
            length 1).

    Returns:
        (N, 3) jerk in mm/s^3.
    """
    u = np.asarray(u, dtype=float).reshape(-1)
    ud = np.asarray(ud, dtype=float).reshape(-1)[:, None]
    udd = np.asarray(udd, dtype=float).reshape(-1)[:, None]
    seg = np.clip(np.searchsorted(params, u, side="right") - 1, 0, len(coeffs) - 1)
    tau = (u - params[seg])[:, None]
    c2, c3 = coeffs[seg, 2], coeffs[seg, 3]
    return 6.0 * c3 * ud**3 + 3.0 * (2.0 * c2 + 6.0 * c3 * tau) * ud * udd


_CHUNK = 4096  # samples per block: a block's temporaries stay in cache and are reused


def eval_timed(params, coeffs, u, ud, udd) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Position, velocity and acceleration of a piecewise cubic under a timing law.

    For each sample k: ``pos = P(u_k)``, ``vel = P'(u_k) ud_k``,
    ``acc = P''(u_k) ud_k^2 + P'(u_k) udd_k``. ``ud`` and ``udd`` may have length 1 (broadcast).
    Parameters outside [params[0], params[-1]] extend the end segments.

    Vectorised in blocks of 4096 samples with in-place operations on flat (n, 3) buffers: the
    plain vectorised form over all samples at once ran 2-3x slower (a temporary per operation,
    each larger than the cache; see benchmarks/bench_planner.py).

    Args:
        params: (s + 1,) segment boundaries; coeffs: (s, 4, 3) segment polynomials.
        u, ud, udd: (N,) parameter and its first two time derivatives.

    Returns:
        (pos, vel, acc), each (N, 3).
    """
    u = np.asarray(u, dtype=float).reshape(-1)
    ud = np.asarray(ud, dtype=float).reshape(-1)
    udd = np.asarray(udd, dtype=float).reshape(-1)
    n, last = len(u), len(coeffs) - 1
    pos, vel, acc = np.empty((n, 3)), np.empty((n, 3)), np.empty((n, 3))
    c0, c1, c2, c3 = (np.ascontiguousarray(coeffs[:, k]) for k in range(4))
    m = min(n, _CHUNK)
    d1, d2, tmp = (np.empty((m, 3)) for _ in range(3))
    uniform = len(ud) == 1 and len(udd) == 1  # one u' and u'' for every sample (uniform scaling)
    g_one, w_one = (float(ud[0]), float(udd[0])) if uniform else (0.0, 0.0)
    if n > 1 and np.all(u[1:] >= u[:-1]):  # sorted (a time grid): count the samples per segment
        cut = np.searchsorted(u, params[1:-1], side="left")
        seg = np.repeat(np.arange(last + 1), np.diff(np.concatenate([[0], cut, [n]])))
    else:
        seg = np.searchsorted(params, u, side="right") - 1
        np.clip(seg, 0, last, out=seg)
    tau = np.repeat(u - params[seg], 3).reshape(n, 3)
    for k0 in range(0, n, _CHUNK):
        k1 = min(k0 + _CHUNK, n)
        b = k1 - k0
        i = seg[k0:k1]
        tb, p, v, a, q, r, x = tau[k0:k1], pos[k0:k1], vel[k0:k1], acc[k0:k1], d1[:b], d2[:b], tmp[:b]
        # P = ((c3 t + c2) t + c1) t + c0, P' = (3 c3 t + 2 c2) t + c1, P'' = 6 c3 t + 2 c2
        np.take(c3, i, axis=0, out=x)
        np.multiply(x, tb, out=p)
        np.multiply(p, 3.0, out=q)
        np.multiply(p, 6.0, out=r)
        np.take(c2, i, axis=0, out=x)
        p += x
        x *= 2.0
        q += x
        r += x
        p *= tb
        q *= tb
        np.take(c1, i, axis=0, out=x)
        p += x
        q += x
        p *= tb
        np.take(c0, i, axis=0, out=x)
        p += x
        if uniform:
            np.multiply(q, g_one, out=v)
            np.multiply(r, g_one * g_one, out=a)
            if w_one != 0.0:
                a += q * w_one
        else:
            g = (ud if len(ud) == 1 else ud[k0:k1])[:, None]
            w = (udd if len(udd) == 1 else udd[k0:k1])[:, None]
            np.multiply(q, g, out=v)
            np.multiply(r, g * g, out=a)
            np.multiply(q, w, out=x)
            a += x
    return pos, vel, acc
