"""Inverse kinematics along a TCP trajectory: :func:`solve_ik` -> :class:`JointTrajectory`.

IK is damped least squares on the arm's FK and analytic Jacobian, warm-started from the previous
sample extrapolated linearly, so a sample at 1 kHz costs about one Newton step. The FK is the
URDF's own chain (its joint origins and axes, read from its XML), composed in compiled loops
(:func:`_fk_rows`, :func:`_dls_rows`; numba, loaded on first use like the dispenser's): exact to
1e-12 mm against yourdfpy, where PyBullet's own FK rounds to single precision (1e-4 mm off). On
a 7,300-sample rim it solves 36-46 k samples per CPU second, 4.0-5.5x PyBullet's
``calculateInverseKinematics`` (null-space mode, called again until the same residual is met),
where it was 1.8-2.5x when it called PyBullet's FK and Jacobian (``benchmarks/bench_robot.py``
prints both). The same solver takes many poses at once (:func:`solve_near`, the start search).

This module and :mod:`cell.world` are the only ones that import PyBullet: for
``method="pybullet"`` and the first sample's seed. The solver works
in metres and radians: its damped least squares weighs 1 m of position error as 1 rad of
orientation error (``damping`` is in those units). Targets come in and residuals go out in mm.
"""

from __future__ import annotations

import dataclasses
import functools
import logging
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp
from tqdm import tqdm

from .arm import Arm, check_reach
from .checks import (
    check_array,
    check_choice,
    check_increasing,
    check_int,
    check_number,
    check_points,
    check_rotations,
)
from .errors import ReachError
from .world import M_PER_MM, to_m

__all__ = ["JointTrajectory", "solve_ik", "solve_points", "solve_near", "tcp_residuals",
           "limit_pull", "singularity", "SINGULAR_RATIO"]

logger = logging.getLogger(__name__)

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class JointTrajectory:
    """Joint values at controller samples, and how well they hit their TCP targets.

    Attributes:
        t_s: (N,) sample times in [s].
        q_rad: (N, dof) joint values in [rad].
        joint_names: (dof,) joint names, base to tool.
        tcp_mm: (N, 3) the TCP targets solved for, world frame, mm.
        tcp_rot: (N, 3, 3) the TCP target rotations, world frame.
        position_residual_mm: (N,) |FK(q) - target| in mm.
        orientation_residual_deg: (N,) rotation angle between FK(q) and the target, degrees.
        velocity_limit: (dof,) joint velocity limits in [rad/s].
        slowdown: time-stretch factor (>= 1) from the input timing that keeps every joint within
            its limits; applied to ``t_s`` when ``slowed``, else only needed.
        slowed: whether ``t_s`` is the input timing stretched (or re-timed) by ``slowdown``.
        method: IK method used (``"dls"`` or ``"pybullet"``).
        qd_rad_s: (N, dof) joint velocities in [rad/s] when known exactly (a joint path under
            a timing law, :func:`cell.jointlimits.sample_joints`); None: finite differences.
        qdd_rad_s2: (N, dof) joint accelerations in [rad/s^2], likewise.
        acceleration_limit: (dof,) joint acceleration limits in [rad/s^2] it was timed for.
    """

    t_s: np.ndarray
    q_rad: np.ndarray
    joint_names: tuple[str, ...]
    tcp_mm: np.ndarray
    tcp_rot: np.ndarray
    position_residual_mm: np.ndarray
    orientation_residual_deg: np.ndarray
    velocity_limit: np.ndarray
    slowdown: float = 1.0
    slowed: bool = False
    method: str = "dls"
    qd_rad_s: np.ndarray | None = None
    qdd_rad_s2: np.ndarray | None = None
    acceleration_limit: np.ndarray | None = None

    @property
    def duration(self) -> float:
        """Duration in [s]."""
        return float(self.t_s[-1] - self.t_s[0])

    def velocities(self) -> np.ndarray:
        """(N, dof) joint velocities in [rad/s] (exact when known, else finite differences)."""
        if self.qd_rad_s is not None:
            return self.qd_rad_s
        if len(self.t_s) < 2:
            return np.zeros_like(self.q_rad)
        return np.gradient(self.q_rad, self.t_s, axis=0)

    def accelerations(self) -> np.ndarray:
        """(N, dof) joint accelerations in [rad/s^2] (exact when known, else finite differences
        of :meth:`velocities`)."""
        if self.qdd_rad_s2 is not None:
            return self.qdd_rad_s2
        if len(self.t_s) < 2:
            return np.zeros_like(self.q_rad)
        return np.gradient(self.velocities(), self.t_s, axis=0)

    def jerks(self) -> np.ndarray:
        """(N-1, dof) joint jerk in [rad/s^3] between consecutive samples: the change of
        acceleration a controller sees from one sample to the next, over the period."""
        return np.diff(self.accelerations(), axis=0) / np.diff(self.t_s)[:, None]

    @property
    def velocity_ratio(self) -> float:
        """Peak |joint velocity| / limit over samples and joints (<= 1 within the limits)."""
        return float(np.max(np.abs(self.velocities()) / self.velocity_limit))

    def motion_summary(self) -> dict:
        """Per joint (by name): peak |velocity| [rad/s], |acceleration| [rad/s^2] and |jerk|
        [rad/s^3] over the samples, and the peaks over their limits."""
        names = list(self.joint_names)
        vel = np.abs(self.velocities()).max(axis=0)
        acc = np.abs(self.accelerations()).max(axis=0)
        jerk = np.abs(self.jerks()).max(axis=0) if len(self.t_s) > 1 else np.zeros(len(names))
        out = {"max_velocity_rad_s": dict(zip(names, vel.tolist(), strict=True)),
               "max_acceleration_rad_s2": dict(zip(names, acc.tolist(), strict=True)),
               "max_jerk_rad_s3": dict(zip(names, jerk.tolist(), strict=True)),
               "velocity_limit_rad_s": dict(zip(names, self.velocity_limit.tolist(), strict=True)),
               "velocity_ratio": float((vel / self.velocity_limit).max())}
        if self.acceleration_limit is not None:
            out["acceleration_limit_rad_s2"] = dict(zip(names, self.acceleration_limit.tolist(),
                                                        strict=True))
            out["acceleration_ratio"] = float((acc / self.acceleration_limit).max())
        return out

    def columns(self) -> list[str]:
        """CSV columns of :meth:`to_csv`: ``t_s``, then ``<joint>_rad`` per joint, then
        ``<joint>_rad_s`` and ``<joint>_rad_s2`` (see :mod:`cell.export`)."""
        from .export import joint_columns

        return joint_columns(self.joint_names)

    def to_csv(self, path: str | os.PathLike, *, force: bool = False) -> Path:
        """Write ``t_s`` and each joint's position, velocity and acceleration at the controller
        rate (:func:`cell.export.write_joints_csv` without the glue column or side file)."""
        from .export import write_joints_csv

        return write_joints_csv(path, self, force=force)


def _rotvec(r: np.ndarray) -> np.ndarray:
    """(3,) rotation vector of a 3x3 rotation: :func:`_rotvec_into`, the solver's own."""
    e = np.empty(6)
    _rotvec_into(np.ascontiguousarray(r, dtype=float), e)
    return e[3:]


# -- the FK and DLS, compiled with numba on first use ----------------------------------------------
# Measured on the whole command (benchmarks/bench_startup.py, bench_robot.py): a warm `solecell
# run` 8.2 s against 10.7 s with the DLS on PyBullet's FK and Jacobian (~60 us a Newton step,
# here ~2 us) and the batch in numpy (~0.15 ms a step for a handful of rows); the start search
# 0.04 s against 0.15 s. The price: ~5 s of compiling once per install (a fresh clone's first
# run), and ~20 ms of cache load per process on top of numba's own start-up, which the
# dispenser pays anyway.

def _fk_rows(fixed, shift, tail, q, p, r, jac, want_jac):
    """FK of the rows of q (N, dof): p (N, 3) m, r (N, 3, 3), and with ``want_jac`` jac (N, 6,
    dof). ``fixed[j]`` (4, 4) takes joint j-1's frame to joint j's (which moves about or, where
    ``shift[j]``, along its z axis), ``tail`` the last joint's frame to the TCP."""
    n, dof = q.shape
    t = np.empty((3, 4))
    u = np.empty((3, 4))
    z = np.empty((dof, 3))
    o = np.empty((dof, 3))
    for i in range(n):
        for j in range(dof):
            f = fixed[j]
            if j == 0:
                for a in range(3):
                    for b in range(4):
                        t[a, b] = f[a, b]
            else:
                for a in range(3):
                    for b in range(4):
                        u[a, b] = t[a, 0] * f[0, b] + t[a, 1] * f[1, b] + t[a, 2] * f[2, b]
                    u[a, 3] += t[a, 3]
                t, u = u, t
            x = q[i, j]
            if shift[j]:
                for a in range(3):
                    t[a, 3] += x * t[a, 2]
            else:
                c, s = math.cos(x), math.sin(x)
                for a in range(3):
                    x0, x1 = t[a, 0], t[a, 1]
                    t[a, 0] = c * x0 + s * x1
                    t[a, 1] = c * x1 - s * x0
            for a in range(3):
                z[j, a] = t[a, 2]
                o[j, a] = t[a, 3]
        for a in range(3):
            for b in range(4):
                u[a, b] = t[a, 0] * tail[0, b] + t[a, 1] * tail[1, b] + t[a, 2] * tail[2, b]
            u[a, 3] += t[a, 3]
            p[i, a] = u[a, 3]
            for b in range(3):
                r[i, a, b] = u[a, b]
        if want_jac:
            for j in range(dof):
                if shift[j]:
                    for a in range(3):
                        jac[i, a, j] = z[j, a]
                        jac[i, 3 + a, j] = 0.0
                else:
                    d0, d1, d2 = p[i, 0] - o[j, 0], p[i, 1] - o[j, 1], p[i, 2] - o[j, 2]
                    jac[i, 0, j] = z[j, 1] * d2 - z[j, 2] * d1
                    jac[i, 1, j] = z[j, 2] * d0 - z[j, 0] * d2
                    jac[i, 2, j] = z[j, 0] * d1 - z[j, 1] * d0
                    for a in range(3):
                        jac[i, 3 + a, j] = z[j, a]


def _rotvec_into(m, e):
    """e[3:6] = the rotation vector of the rotation m (3, 3): from its skew part near identity,
    through its quaternion beyond ~150 deg."""
    v0, v1, v2 = 0.5 * (m[2, 1] - m[1, 2]), 0.5 * (m[0, 2] - m[2, 0]), 0.5 * (m[1, 0] - m[0, 1])
    c = 0.5 * (m[0, 0] + m[1, 1] + m[2, 2] - 1.0)
    s = math.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    if c >= -0.9:
        k = 1.0 if s < 1e-12 else math.atan2(s, c) / s
        e[3], e[4], e[5] = v0 * k, v1 * k, v2 * k
        return
    # near a half turn: the quaternion from the largest of its terms (Shepperd)
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr > m[0, 0] and tr > m[1, 1] and tr > m[2, 2]:
        w = math.sqrt(1.0 + tr) * 0.5
        x, y, zz = (m[2, 1] - m[1, 2]) / (4 * w), (m[0, 2] - m[2, 0]) / (4 * w), (m[1, 0] - m[0, 1]) / (4 * w)
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        x = math.sqrt(1.0 + 2 * m[0, 0] - tr) * 0.5
        w, y, zz = (m[2, 1] - m[1, 2]) / (4 * x), (m[0, 1] + m[1, 0]) / (4 * x), (m[0, 2] + m[2, 0]) / (4 * x)
    elif m[1, 1] >= m[2, 2]:
        y = math.sqrt(1.0 + 2 * m[1, 1] - tr) * 0.5
        w, x, zz = (m[0, 2] - m[2, 0]) / (4 * y), (m[0, 1] + m[1, 0]) / (4 * y), (m[1, 2] + m[2, 1]) / (4 * y)
    else:
        zz = math.sqrt(1.0 + 2 * m[2, 2] - tr) * 0.5
        w, x = (m[1, 0] - m[0, 1]) / (4 * zz), (m[0, 2] + m[2, 0]) / (4 * zz)
        y = (m[1, 2] + m[2, 1]) / (4 * zz)
    if w < 0:
        w, x, y, zz = -w, -x, -y, -zz
    sv = math.sqrt(x * x + y * y + zz * zz)
    k = 2.0 * math.atan2(sv, w) / sv if sv > 1e-300 else 2.0
    e[3], e[4], e[5] = x * k, y * k, zz * k


def _solve_spd6(a, rhs, out):
    """out = a^-1 rhs for a symmetric positive definite (6, 6) a (Cholesky; a is overwritten)."""
    for j in range(6):
        d = a[j, j]
        for k in range(j):
            d -= a[j, k] * a[j, k]
        d = math.sqrt(d)
        a[j, j] = d
        for i in range(j + 1, 6):
            x = a[i, j]
            for k in range(j):
                x -= a[i, k] * a[j, k]
            a[i, j] = x / d
    for i in range(6):  # L y = rhs
        x = rhs[i]
        for k in range(i):
            x -= a[i, k] * out[k]
        out[i] = x / a[i, i]
    for i in range(5, -1, -1):  # L^T out = y
        x = out[i]
        for k in range(i + 1, 6):
            x -= a[k, i] * out[k]
        out[i] = x / a[i, i]


def _dls_rows(fixed, shift, tail, p_t, r_t, q, lo, hi, tol_m, tol_rad, max_iter, damping,
              max_step, mid, weight, cap, use_pull, use_cap, pull_gain, relax, ep, eo, iters):
    """:func:`_newton` on every row of q (N, dof) in place, toward the poses (p_t (N, 3),
    r_t (N, 3, 3)); ep, eo, iters (N,) get the final errors and iterations. The pull (mid,
    weight, cap: :func:`limit_pull`) acts where ``use_pull`` (its cap where ``use_cap``)."""
    n, dof = q.shape
    qi = np.empty((1, dof))
    p = np.empty((1, 3))
    r = np.empty((1, 3, 3))
    jac = np.empty((1, 6, dof))
    e = np.empty(6)
    m = np.empty((3, 3))
    a = np.empty((6, 6))
    y = np.empty(6)
    jg = np.empty(6)
    dq = np.empty(dof)
    g = np.empty(dof)
    lam2 = damping * damping
    for i in range(n):
        for k in range(dof):
            qi[0, k] = q[i, k]
        for it in range(max_iter + relax + 1):
            _fk_rows(fixed, shift, tail, qi, p, r, jac, True)
            for c in range(3):
                e[c] = p_t[i, c] - p[0, c]
            for c in range(3):  # r_t r^T
                for b in range(3):
                    m[c, b] = (r_t[i, c, 0] * r[0, b, 0] + r_t[i, c, 1] * r[0, b, 1]
                               + r_t[i, c, 2] * r[0, b, 2])
            _rotvec_into(m, e)
            ep_i = math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2])
            eo_i = math.sqrt(e[3] * e[3] + e[4] * e[4] + e[5] * e[5])
            if (ep_i <= tol_m and eo_i <= tol_rad and it >= relax) or it == max_iter + relax:
                ep[i], eo[i], iters[i] = ep_i, eo_i, it
                break
            j = jac[0]
            for c in range(6):  # a = J J^T + damping^2 I
                for b in range(c + 1):
                    x = 0.0
                    for k in range(dof):
                        x += j[c, k] * j[b, k]
                    a[c, b] = x
                    a[b, c] = x
                a[c, c] += lam2
            gain = 0.05 if it < relax else (pull_gain if it == 0 else 0.0)
            pull = use_pull and gain > 0
            if pull:  # J g, before the solve overwrites a
                for k in range(dof):
                    g[k] = weight[k] * (mid[k] - qi[0, k])
                for c in range(6):
                    x = 0.0
                    for k in range(dof):
                        x += j[c, k] * g[k]
                    jg[c] = x
            a2 = a.copy() if pull else a
            _solve_spd6(a, e, y)
            for k in range(dof):
                x = 0.0
                for c in range(6):
                    x += j[c, k] * y[c]
                dq[k] = x
            if pull:
                _solve_spd6(a2, jg, y)
                scale = 1.0
                for k in range(dof):
                    x = 0.0
                    for c in range(6):
                        x += j[c, k] * y[c]
                    g[k] = gain * (g[k] - x)  # the null-space step
                    if it >= relax and use_cap:
                        scale = min(scale, cap[k] / max(abs(g[k]), 1e-300))
                for k in range(dof):
                    dq[k] += g[k] * scale
            step = 0.0
            for k in range(dof):
                step = max(step, abs(dq[k]))
            scale = max_step / step if step > max_step else 1.0
            for k in range(dof):
                qi[0, k] = min(max(qi[0, k] + dq[k] * scale, lo[k]), hi[k])
        for k in range(dof):
            q[i, k] = qi[0, k]


@functools.cache
def _kernels():
    """The compiled ``(_fk_rows, _dls_rows)``; the module's names are bound to the compiled
    helpers first, which is how :func:`_dls_rows` calls them compiled."""
    import numba

    jit = numba.njit(cache=True, nogil=True, error_model="numpy")
    for name in ("_fk_rows", "_rotvec_into", "_solve_spd6"):
        globals()[name] = jit(globals()[name])
    return _fk_rows, jit(_dls_rows)


class _Kinematics:
    """The arm's TCP kinematics at joint values q, world frame, metres: the URDF's chain,
    compiled (:meth:`fk`, :meth:`poses`: what the solver uses), and PyBullet's own FK, Jacobian
    and IK (:meth:`pose`, :meth:`jacobian`, :meth:`pybullet_ik`: ``method="pybullet"``, the
    first sample's seed, and the tests' independent reference), called directly.
    """

    def __init__(self, arm: Arm):
        import pybullet as pb  # loaded (quietly) by the arm's World already

        self.arm, self.cid, self.body, self.tool = arm, arm.client, arm.body, arm.tool_index
        self.idx = list(arm.joint_indices)
        # calculateJacobian and calculateInverseKinematics take every movable DOF of the body:
        # the chain's slots among them
        dofs = [j.index for j in arm.world.joint_infos(arm.body) if j.kind != "fixed"]
        self.slots = [dofs.index(j) for j in arm.joint_indices]
        self.q_full = [0.0] * len(dofs)
        self.zeros = [0.0] * len(dofs)
        self.offset = to_m(arm.tcp_offset_mm)  # the TCP in the tool link's frame, m
        self.r_tcp = arm.tcp_rotation
        # calculateJacobian takes the point in the link's frame (its docs say the centre of
        # mass's: taken so, the KUKA's and the Panda's Jacobians were 0.02-0.04 m/rad off
        # central differences of the FK; tests/test_ik.py::test_batched_fk_is_pybullets_fk)
        self.tool_local = self.offset.tolist()
        self.rb = np.array(pb.getMatrixFromQuaternion(arm.base_orientation_xyzw.tolist())
                           ).reshape(3, 3)
        self.jac = np.empty((6, arm.dof))
        self._reset, self._link_state = pb.resetJointStatesMultiDof, pb.getLinkState
        self._matrix, self._jacobian = pb.getMatrixFromQuaternion, pb.calculateJacobian
        self._ik = pb.calculateInverseKinematics
        self._joint_states = pb.getJointStates
        self._chain: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # see chain

    def poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP poses at joint values q (N, dof), world frame: ((N, 3) m, (N, 3, 3)), batched
        (:meth:`fk` without the Jacobians)."""
        p, r, _ = self._fk(q, jacobian=False)
        return p, r

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """TCP poses and Jacobians at joint values q (N, dof), world frame, batched: ((N, 3) m,
        (N, 3, 3), (N, 6, dof) with linear rows in m/rad and angular rows in rad/rad).

        The chain is the URDF's (joint origins and axes from its XML, in double precision, on
        the arm's base pose), composed in compiled loops (:func:`_fk_rows`) with every joint
        turned about its frame's z axis;
        each joint's Jacobian column comes from that axis z and the joint's origin o:
        (z x (p - o), z) for a turn, (z, 0) for a shift. 7 300 samples of the Indy7 in ~1 ms
        (poses alone), where :meth:`pose` one by one takes ~94 ms (it resets the joints and asks
        PyBullet for the link state each time; ``benchmarks/bench_robot.py``). It agrees with
        yourdfpy's FK of the same URDF to 1e-12 mm; PyBullet's own FK is up to 1e-4 mm off both
        (it turns joints in single precision): ``tests/test_ik.py::test_batched_fk_is_pybullets_fk``.
        """
        p, r, jac = self._fk(q, jacobian=True)
        assert jac is not None
        return p, r, jac

    def _fk(self, q: np.ndarray, jacobian: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        q = np.ascontiguousarray(q, dtype=float)
        n = len(q)
        p, r = np.empty((n, 3)), np.empty((n, 3, 3))
        jac = np.empty((n, 6, q.shape[1]) if jacobian else (0, 6, q.shape[1]))
        _kernels()[0](*self.chain, q, p, r, jac, jacobian)
        return p, r, (jac if jacobian else None)

    @property
    def chain(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The URDF's chain as the kernels take it: ``(fixed (dof, 4, 4), shift (dof,) bool,
        tail (4, 4))`` (:meth:`_read_chain`), read once."""
        if self._chain is None:
            self._chain = self._read_chain()
        return self._chain

    def _read_chain(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The chain from the URDF's XML: ``(fixed, shift, tail)``, with ``fixed[j]`` (4, 4)
        the transform from joint j-1's frame (the base's pose for j = 0) to joint j's, turned so
        that the joint moves about or along z; ``tail`` from the last joint's frame to the TCP."""
        from .profile import MOVABLE, urdf_joint_origins, urdf_tree

        arm = self.arm
        _, parent = urdf_tree(arm.urdf)
        origins = urdf_joint_origins(arm.urdf)
        chain, link = [], arm.tool_link
        while link in parent:  # tool to root
            name, kind, link = parent[link]
            chain.append((name, kind))
        assert tuple(n for n, k in reversed(chain) if k in MOVABLE) == tuple(arm.joint_names)
        acc = np.eye(4)  # the URDF's root link frame in the world
        acc[:3, :3] = Rotation.from_quat(arm.base_orientation_xyzw).as_matrix()
        acc[:3, 3] = to_m(arm.base_position_mm)
        fixed, shift = [], []
        for name, kind in reversed(chain):
            xyz, rpy, axis = origins[name]
            step = np.eye(4)
            step[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # URDF: Rz(y) Ry(p) Rx(r)
            step[:3, 3] = xyz
            acc = acc @ step
            if kind in MOVABLE:
                turn = np.eye(4)  # a rotation taking z to the axis
                turn[:3, :3] = Rotation.align_vectors([axis], [[0.0, 0.0, 1.0]])[0].as_matrix()
                fixed.append(acc @ turn)
                shift.append(kind == "prismatic")
                acc = turn.T
        tcp = np.eye(4)
        tcp[:3, :3], tcp[:3, 3] = self.r_tcp, self.offset
        return np.array(fixed), np.array(shift, dtype=bool), acc @ tcp

    def pose(self, q):
        """TCP ((3,) position in m, (3, 3) rotation) at q, world frame (the arm is left at q)."""
        self._reset(self.body, self.idx, [[x] for x in q.tolist()], physicsClientId=self.cid)
        s = self._link_state(self.body, self.tool, computeForwardKinematics=1,
                             physicsClientId=self.cid)
        r = np.array(self._matrix(s[5])).reshape(3, 3)
        return np.array(s[4]) + r @ self.offset, r @ self.r_tcp

    def jacobian(self, q):
        """(6, dof) world-frame Jacobian of the TCP at q: linear rows in m/rad, angular rad/rad."""
        for slot, x in zip(self.slots, q.tolist(), strict=True):
            self.q_full[slot] = x
        lin, ang = self._jacobian(self.body, self.tool, self.tool_local, self.q_full, self.zeros,
                                  self.zeros, physicsClientId=self.cid)
        # PyBullet gives the Jacobian in the base frame's orientation
        self.jac[:3] = self.rb @ np.asarray(lin)[:, self.slots]
        self.jac[3:] = self.rb @ np.asarray(ang)[:, self.slots]
        return self.jac

    def full(self, values) -> list[float]:
        """Per-chain-joint values spread over all of the body's DOFs (others 0)."""
        out = [0.0] * len(self.zeros)
        for slot, v in zip(self.slots, np.asarray(values, dtype=float).tolist(), strict=True):
            out[slot] = v
        return out

    def pybullet_ik(self, p_t, r_t, rest, opts) -> np.ndarray:
        """One call of PyBullet's IK from the current pose toward the TCP pose (p_t m, r_t):
        the chain's joint values. PyBullet solves for the tool link's frame: the TCP target is
        carried back through the TCP offset first."""
        r_link = r_t @ self.r_tcp.T
        quat = Rotation.from_matrix(r_link).as_quat().tolist()
        sol = self._ik(self.body, self.tool, (p_t - r_link @ self.offset).tolist(), quat,
                       restPoses=self.full(rest), physicsClientId=self.cid, **opts)
        return np.asarray(sol)[self.slots]


def limit_pull(lo: np.ndarray, hi: np.ndarray, cap=None):
    """The null-space pull of a redundant arm toward joint-limit margin: ``(mid, weight, cap)``.

    A step ``weight * (mid - q)`` is the gradient descent of sum(((q - mid) / half range)^2),
    scaled so that equal ranges give a plain pull toward mid-range; joints without limits
    (continuous) get weight 0. ``cap`` (dof,) is the most a joint may move in one step [rad]
    (None: no cap).
    """
    finite = np.isfinite(lo) & np.isfinite(hi)
    half = np.where(finite, (hi - lo) / 2, np.inf)
    mid = np.where(finite, (lo + hi) / 2, 0.0)
    ref = np.median(half[finite]) if finite.any() else 1.0
    return mid, np.where(finite, (ref / half) ** 2, 0.0), cap


NULL_SPACE_TAU_S = 0.5
"""Time constant in [s] of a redundant arm's posture relaxing toward mid-range along a path."""
NULL_SPACE_SPEED = 0.1
"""The fastest a joint moves in the null space, as a fraction of its velocity limit. Unbounded,
the pull raced: once per IK iteration at 1 kHz it moved the iiwa's joints at ~50 rad/s (its TCP
330 mm/s off the plan); once per sample with a 0.5 s time constant it still turned the Panda's
first joint at 1.3x its limit far from mid-range."""


def _newton(kin: _Kinematics, p_t, r_t, q, lo, hi, tol_m, tol_rad, max_iter, damping, max_step,
            pull=None, pull_gain=0.0, relax=0):
    """Damped least squares from q (dof,) toward the pose (p_t (3,) m, r_t (3, 3)); returns (q,
    e_p m, e_o rad, iterations): one row of :func:`_newton_batch`."""
    q, ep, eo, it = _newton_batch(kin, p_t, r_t, q[None], lo, hi, tol_m, tol_rad, max_iter,
                                  damping, max_step, pull, pull_gain, relax)
    return q[0], float(ep[0]), float(eo[0]), int(it[0])


def _newton_batch(kin: _Kinematics, p_t, r_t, q, lo, hi, tol_m, tol_rad, max_iter, damping,
                  max_step, pull=None, pull_gain=0.0, relax=0):
    """Damped least squares for N poses at once, on the URDF's FK and Jacobian (compiled:
    :func:`_dls_rows`): targets ``p_t`` (N, 3) or (3,) m and ``r_t`` (N, 3, 3) or (3, 3), seeds
    ``q`` (N, dof), each row on its own until it meets the tolerances (or ``max_iter``), every
    iterate within the joint limits and no joint moving more than ``max_step`` rad a step.
    Returns (q (N, dof), e_p (N,) m, e_o (N,) rad, iterations (N,)).

    For a redundant arm, ``pull`` (:func:`limit_pull`, with a cap: the most each joint may move
    in one step, rad) moves the posture toward mid-range in the Jacobian's null space, which
    changes nothing at the TCP: a 7-axis arm keeps its margin to the joint limits around a
    closed loop instead of drifting into one. The first step takes ``pull_gain`` of the way (one
    sample's share of :data:`NULL_SPACE_TAU_S`), within the cap; ``relax`` more steps are taken,
    a twentieth of the way each, even once the tolerances are met (a start settling into its
    posture at a fixed target).

    A row-step costs ~2 us; on PyBullet's FK and Jacobian it took ~60 us, and in numpy over all
    rows ~0.15 ms for a handful of rows (``benchmarks/bench_robot.py`` prints the IK's rate)."""
    q = np.array(q, dtype=float, order="C")
    n, dof = q.shape
    p_t = np.ascontiguousarray(np.broadcast_to(p_t, (n, 3)), dtype=float)
    r_t = np.ascontiguousarray(np.broadcast_to(r_t, (n, 3, 3)), dtype=float)
    ep, eo, iters = np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int64)
    zero = np.zeros(dof)
    mid, weight, cap = pull if pull is not None else (zero, zero, None)
    _kernels()[1](*kin.chain, p_t, r_t, q, np.asarray(lo, dtype=float), np.asarray(hi, dtype=float),
                  float(tol_m), float(tol_rad), int(max_iter), float(damping), float(max_step),
                  np.asarray(mid, dtype=float), np.asarray(weight, dtype=float),
                  zero if cap is None else np.asarray(cap, dtype=float), pull is not None,
                  cap is not None, float(pull_gain), int(relax), ep, eo, iters)
    return q, ep, eo, iters


def _first_guess(kin: _Kinematics, p_t, r_t, q_home, lo, hi, damping, opts):
    """A seed for the first sample: PyBullet's IK from the home pose (it picks natural postures
    from far away), else small steps from home so that DLS follows a continuous path instead
    of jumping (e.g. through a half-turn flip of the flange)."""
    q, ep, eo, _ = _pybullet_ik(kin, p_t, r_t, q_home, lo, hi, 1e-3, 1e-2, 10, opts)
    if ep <= 1e-3 and eo <= 1e-2:
        return q
    q = q_home
    p0, r0 = (x[0] for x in kin.poses(q[None]))
    ang = np.linalg.norm(_rotvec(r_t @ r0.T))
    k = max(int(np.linalg.norm(p_t - p0) / 0.02), int(ang / (10 * _DEG)), 1)
    slerp = Slerp([0.0, 1.0], Rotation.from_matrix(np.stack([r0, r_t])))
    for s in np.linspace(0, 1, k + 1)[1:]:
        q = _newton(kin, p0 + s * (p_t - p0), slerp(s).as_matrix(), q, lo, hi, 1e-3, 1e-2, 20,
                    damping, 0.2)[0]
    return q


def _pybullet_ik(kin: _Kinematics, p_t, r_t, q, lo, hi, tol_m, tol_rad, max_iter, opts):
    """PyBullet's null-space IK, called again from its own answer until the residual is met.

    The rest pose is the current iterate: the null-space mode (which needs limits, ranges and
    rest poses) keeps the limits; a far rest pose would pull the answer off the target.
    """
    for it in range(max_iter + 1):
        p, r = kin.pose(q)
        ep = float(np.linalg.norm(p_t - p))
        eo = float(np.linalg.norm(_rotvec(r_t @ r.T)))
        if (ep <= tol_m and eo <= tol_rad) or it == max_iter:
            return q, ep, eo, it
        # the body is at q (kin.pose reset it): PyBullet starts there. Its currentPositions
        # argument was seen to send the solver astray, so it is not used.
        q = np.clip(kin.pybullet_ik(p_t, r_t, q, opts), lo, hi)
    raise AssertionError("unreachable")  # pragma: no cover


def solve_points(arm: Arm, positions_mm, rotations, *, t_s=None, q0=None, method: str = "dls",
                 tol_mm: float = 1e-3, tol_deg: float = 1e-3, max_iter: int = 20,
                 damping: float = 1e-4, progress: bool = False):
    """Joint values for a sequence of TCP poses, each warm-started from the ones before.

    The IK of :func:`solve_ik` without the re-timing: ``(q (N, dof) rad, position residual (N,)
    mm, orientation residual (N,) deg)``. ``t_s`` (N,) [s] only paces a redundant arm's
    null-space pull (default 1 ms apart). Other arguments and errors as :func:`solve_ik`.
    """
    p = check_points(positions_mm, "positions_mm")
    r = check_rotations(rotations, len(p))
    t = np.arange(len(p)) * 1e-3 if t_s is None else check_array(t_s, "t_s", (len(p),))
    check_choice(method, "method", ("dls", "pybullet"))
    check_number(tol_mm, "tol_mm", positive=True)
    check_number(tol_deg, "tol_deg", positive=True)
    check_int(max_iter, "max_iter", low=1)
    check_number(damping, "damping", low=0.0)
    check_reach(arm, p, what="sample")
    if q0 is not None:
        q_seed = check_array(q0, "q0", (arm.dof,))
    elif arm.home_rad is not None:
        q_seed = arm.home_rad
    else:
        from .startpose import find_start

        q_seed = find_start(arm, p, r).q_rad
    q, pres, ores, iters = _solve_samples(arm, p, r, t, q_seed, method, tol_mm, tol_deg,
                                          max_iter, damping, progress)
    logger.info("IK (%s): %d samples, %.2f iterations/sample, residual max %.2g mm / %.2g deg",
                method, len(p), iters / len(p), pres.max(), ores.max())
    return q, pres, ores


def solve_near(arm: Arm, positions_mm, rotations, seeds_rad, *, tol_mm: float = 1e-4,
               tol_deg: float = 1e-4, max_iter: int = 20, damping: float = 1e-4) -> np.ndarray:
    """(N, dof) joint values for TCP poses, each by damped least squares from its own seed
    (N, dof) (e.g. an interpolation of its neighbours' solutions), within the joint limits; all
    at once (:func:`_newton_batch`).

    Raises:
        ReachError: a pose not met from its seed (``index``).
    """
    p = to_m(check_points(positions_mm, "positions_mm"))
    r = check_rotations(rotations, len(p))
    seeds = check_array(seeds_rad, "seeds_rad", (len(p), arm.dof))
    kin = _Kinematics(arm)
    lo, hi = arm.lower_rad, arm.upper_rad
    tol_m, tol_rad = tol_mm * M_PER_MM, tol_deg * _DEG
    q, ep, eo, _ = _newton_batch(kin, p, r, np.clip(seeds, lo, hi), lo, hi, tol_m, tol_rad,
                                 max_iter, damping, 0.2)
    for k in np.flatnonzero((ep > tol_m) | (eo > tol_rad))[:1].tolist():
        _fail(kin, k, p[k] / M_PER_MM, r[k], q[k], ep[k], eo[k], tol_m, tol_rad, damping)
    return q


def tcp_residuals(arm: Arm, q_rad, positions_mm, rotations) -> tuple[np.ndarray, np.ndarray]:
    """How far FK at joint values (N, dof) is from TCP targets: ((N,) mm, (N,) degrees)."""
    kin = _Kinematics(arm)
    q = check_array(q_rad, "q_rad", (None, arm.dof))
    p = to_m(check_points(positions_mm, "positions_mm"))
    r = check_rotations(rotations, len(q))
    pk, rk = kin.poses(q)
    pres = np.linalg.norm(pk - p, axis=1) / M_PER_MM
    d = r @ np.swapaxes(rk, 1, 2)  # the turn left, r rk^T: its angle from sine and cosine parts
    sin = 0.5 * np.linalg.norm(np.stack([d[:, 2, 1] - d[:, 1, 2], d[:, 0, 2] - d[:, 2, 0],
                                         d[:, 1, 0] - d[:, 0, 1]], axis=1), axis=1)
    cos = 0.5 * (np.trace(d, axis1=1, axis2=2) - 1.0)
    return pres, np.degrees(np.arctan2(sin, cos))


def solve_ik(arm: Arm, positions_mm, rotations, *, t_s=None, q0=None, method: str = "dls",
             tol_mm: float = 1e-3, tol_deg: float = 1e-3, max_iter: int = 20,
             damping: float = 1e-4, slow_down: bool = True, velocity_margin: float = 0.99,
             max_slowdown: float = 20.0, progress: bool = False) -> JointTrajectory:
    """Joint values for every sample of a task-space TCP trajectory, warm-started in order.

    Each sample starts from the previous solution extrapolated linearly (the first from ``q0``
    or ``arm.home_rad``, with more iterations). Joint limits are enforced on every iterate. The
    default tolerances are far inside the usual requirement (0.05 mm, 0.1 deg) because the
    residual's sample-to-sample jitter becomes joint velocity noise (0.05 mm at 1 kHz would be
    50 mm/s) that the motors' velocity feed-forward would follow. Velocities here are finite
    differences and only the velocity limits are checked, by a uniform slow-down: a cell times
    its joints with :mod:`cell.jointlimits` instead (acceleration limits too, exactly).

    Args:
        arm: the arm.
        positions_mm: (N, 3) TCP targets, world frame, mm.
        rotations: (N, 3, 3) TCP target rotations, world frame.
        t_s: (N,) increasing sample times in [s]; default 1 ms apart.
        q0: (dof,) seed of the first sample; default ``arm.home_rad``, or if the arm has no
            home, the start found by :func:`cell.startpose.find_start` (the same for any copy
            of a URDF: nothing depends on its path).
        method: ``"dls"`` (damped least squares on the URDF's chain, the default: fastest,
            see ``benchmarks/bench_robot.py``) or ``"pybullet"`` (``calculateInverseKinematics``
            in null-space mode, repeated from its own answer).
        tol_mm: position residual to reach per sample, mm.
        tol_deg: orientation residual to reach per sample, degrees.
        max_iter: iterations per sample (10x that for the first sample).
        damping: DLS damping (in the Jacobian's units: m and rad).
        slow_down: if the joint velocities exceed their limits, stretch the timing by the factor
            needed (samples re-timed at the same period: positions linear, rotations slerped)
            and solve again; the result says by how much (``slowdown``).
        velocity_margin: when slowing down, aim at this fraction of the velocity limits.
        max_slowdown: a larger factor means a jump, not a fast path: ReachError.
        progress: show a tqdm bar.

    Returns:
        JointTrajectory.

    Raises:
        InputError: bad shapes, non-finite values, non-increasing times, unknown method.
        ReachError: a sample out of reach (pre-check or no convergence), held at a joint limit,
            at a singularity (a singular home: "singular start"), whose orientation cannot be
            met, or where the joints jump (a singularity or a change of IK branch: more than
            ``max_slowdown`` too fast); ``index`` is the sample.
    """
    p = check_points(positions_mm, "positions_mm")
    r = check_rotations(rotations, len(p))
    n = len(p)
    t = np.arange(n) * 1e-3 if t_s is None else check_increasing(check_array(t_s, "t_s", (n,)))
    check_choice(method, "method", ("dls", "pybullet"))
    check_number(velocity_margin, "velocity_margin", low=0.0, low_open=True, high=1.0)
    check_number(max_slowdown, "max_slowdown", low=1.0)

    def solve(p_, r_, t_, q0_):
        return solve_points(arm, p_, r_, t_s=t_, q0=q0_, method=method, tol_mm=tol_mm,
                            tol_deg=tol_deg, max_iter=max_iter, damping=damping, progress=progress)

    q, pres, ores = solve(p, r, t, q0)
    jt = JointTrajectory(t, q, arm.joint_names, p, r, pres, ores, arm.velocity_limit,
                         method=method)
    ratio = jt.velocity_ratio
    logger.info("IK (%s): peak joint velocity %.0f %% of limit", method, 100 * ratio)
    if ratio <= 1.0:
        return jt
    factor = ratio / velocity_margin
    if factor > max_slowdown:
        qd = np.abs(jt.velocities()) / arm.velocity_limit
        k, j = np.unravel_index(np.argmax(qd), qd.shape)
        raise ReachError(f"sample {k}: joint '{arm.joint_names[j]}' would turn at "
                         f"{qd[k, j] * arm.velocity_limit[j]:.3g} rad/s ({qd[k, j]:.0f}x its limit):"
                         " the path passes a singularity or the IK changed branch",
                         index=int(k), reason="joint velocity")
    if not slow_down:
        logger.warning("joint velocities reach %.2f x their limits: the trajectory needs slowing "
                       "by %.3f", ratio, ratio)
        return dataclasses.replace(jt, slowdown=ratio)
    logger.warning("joint velocities reach %.2f x their limits: slowing the trajectory by %.3f",
                   ratio, factor)
    t2, p2, r2 = _retime(t, p, r, factor)
    q2, pres2, ores2 = solve(p2, r2, t2, q[0])
    return JointTrajectory(t2, q2, arm.joint_names, p2, r2, pres2, ores2, arm.velocity_limit,
                           slowdown=factor, slowed=True, method=method)


def _retime(t, p, r, factor):
    """Samples of the same path at the same period over ``factor`` times the duration."""
    dt = float(np.median(np.diff(t)))
    t_new = t[0] + np.arange(0.0, (t[-1] - t[0]) * factor + 0.5 * dt, dt)
    t_new[-1] = min(t_new[-1], t[0] + (t[-1] - t[0]) * factor)
    src = t[0] + (t_new - t[0]) / factor
    p_new = np.column_stack([np.interp(src, t, p[:, k]) for k in range(3)])
    r_new = Slerp(t, Rotation.from_matrix(r))(np.clip(src, t[0], t[-1])).as_matrix()
    return t_new, p_new, r_new


def _solve_samples(arm, p_mm, r, t_s, q_seed, method, tol_mm, tol_deg, max_iter, damping,
                   progress):
    kin = _Kinematics(arm)
    lo, hi = arm.lower_rad, arm.upper_rad
    tol_m, tol_rad = tol_mm * M_PER_MM, tol_deg * _DEG
    p_m = to_m(p_mm)
    n = len(p_m)
    q_out = np.empty((n, arm.dof))
    pres = np.empty(n)
    ores = np.empty(n)
    total = 0
    span = np.where(np.isfinite(hi - lo), hi - lo, 4 * math.pi)
    opts = dict(lowerLimits=kin.full(np.where(np.isfinite(lo), lo, -2 * math.pi)),
                upperLimits=kin.full(np.where(np.isfinite(hi), hi, 2 * math.pi)),
                jointRanges=kin.full(span), maxNumIterations=20,
                residualThreshold=0.1 * tol_m)
    q_prev = q = np.clip(q_seed, lo, hi)
    dt = float(np.median(np.diff(t_s))) if n > 1 else 1.0
    pull = (limit_pull(lo, hi, NULL_SPACE_SPEED * arm.velocity_limit * dt) if arm.dof > 6
            else None)
    for k in tqdm(range(n), disable=not progress, desc="IK", unit="sample"):
        if k < 2:
            guess = q
        elif pull is None:
            guess = np.clip(2 * q - q_prev, lo, hi)
        else:  # only the last step's motion of the TCP is extrapolated: its null-space part
            # would add up sample after sample (the Panda's first joint raced to 1.2x its limit)
            j = kin.fk(q[None])[2][0]
            v = q - q_prev
            guess = np.clip(q + j.T @ np.linalg.solve(j @ j.T + damping ** 2 * np.eye(6), j @ v),
                            lo, hi)
        iters = 10 * max_iter if k == 0 else max_iter
        if k == 0 and method == "dls":
            guess = _first_guess(kin, p_m[0], r[0], guess, lo, hi, damping, opts)
        if method == "dls":
            qk, ep, eo, it = _newton(kin, p_m[k], r[k], guess, lo, hi, tol_m, tol_rad, iters,
                                     damping, 0.2, pull, min(dt / NULL_SPACE_TAU_S, 1.0),
                                     relax=200 if k == 0 and pull is not None else 0)
        else:
            qk, ep, eo, it = _pybullet_ik(kin, p_m[k], r[k], guess, lo, hi, tol_m, tol_rad,
                                          iters, opts)
        total += it
        if ep > tol_m or eo > tol_rad:
            _fail(kin, k, p_mm[k], r[k], qk, ep, eo, tol_m, tol_rad, damping,
                  seed=np.clip(q_seed, lo, hi) if k == 0 else None)
        q_prev, q = q, qk
        q_out[k], pres[k], ores[k] = qk, ep / M_PER_MM, eo / _DEG
    return q_out, pres, ores, total


SINGULAR_RATIO = 1e-3
"""A Jacobian whose smallest singular value is below this fraction of its largest is singular
(the arm stretched, folded or with two axes aligned: it cannot move the TCP in every direction)."""


def singularity(jacobian: np.ndarray):
    """Smallest over largest singular value of a (6, dof) Jacobian (m/rad and rad/rad rows):
    0 at a singularity, up to 1 when every direction is as easy as every other. For (N, 6, dof)
    Jacobians, (N,) of them."""
    sv = np.linalg.svd(jacobian, compute_uv=False)
    ratio = np.where(sv[..., 0] > 0, sv[..., -1] / np.where(sv[..., 0] > 0, sv[..., 0], 1.0), 0.0)
    return float(ratio) if ratio.ndim == 0 else ratio


def _fail(kin, k, p_mm, r_t, q, ep, eo, tol_m, tol_rad, damping, seed=None):
    """Raise the ReachError that names why sample k was not met at the final iterate q: a
    singular start configuration (``seed``, for the first sample), a joint limit only if a
    joint at its limit is one the step needs to move further out, a singularity, the
    orientation, or the reach."""
    arm = kin.arm
    at = f"sample {k} at ({p_mm[0]:.1f}, {p_mm[1]:.1f}, {p_mm[2]:.1f}) mm"
    res = f"residual {ep / M_PER_MM:.3g} mm / {eo / _DEG:.3g} deg"
    if seed is not None:
        ratio = singularity(kin.fk(np.asarray(seed, dtype=float)[None])[2][0])
        if ratio < SINGULAR_RATIO:
            raise ReachError(f"{at}: singular start: the home configuration "
                             f"{np.round(seed, 3).tolist()} rad is singular (singular value "
                             f"ratio {ratio:.1e}), so the IK cannot leave it toward the path "
                             f"({res}); give another home or let the start be searched "
                             "(no home)", index=k, reason="singular")
    p, r, j = (x[0] for x in kin.fk(q[None]))
    e = np.concatenate([to_m(p_mm) - p, _rotvec(r_t @ r.T)])
    dq = j.T @ np.linalg.solve(j @ j.T + damping ** 2 * np.eye(6), e)
    span = np.maximum(np.where(np.isfinite(arm.upper_rad - arm.lower_rad),
                               arm.upper_rad - arm.lower_rad, 1.0), 1.0)
    held_lo = (q - arm.lower_rad <= 1e-6 * span) & (dq < 0)
    held_hi = (arm.upper_rad - q <= 1e-6 * span) & (dq > 0)
    if held_lo.any() or held_hi.any():
        jj = int(np.flatnonzero(held_lo | held_hi)[np.argmax(np.abs(dq[held_lo | held_hi]))])
        side = "lower" if held_lo[jj] else "upper"
        lim = arm.lower_rad[jj] if held_lo[jj] else arm.upper_rad[jj]
        raise ReachError(f"{at}: joint limit: '{arm.joint_names[jj]}' is held at its {side} "
                         f"limit {lim:.3f} rad ({res})", index=k, reason="joint limit")
    ratio = singularity(j)
    if ratio < SINGULAR_RATIO:
        raise ReachError(f"{at}: singular: the arm is stretched, folded or has two axes aligned "
                         f"there (singular value ratio {ratio:.1e}; {res}); give another home "
                         "or let the start be searched", index=k, reason="singular")
    if ep <= tol_m:
        raise ReachError(f"{at}: orientation cannot be met ({res})", index=k,
                         reason="orientation")
    raise ReachError(f"{at}: out of reach: no IK solution continues from the previous sample "
                     f"({res})", index=k, reason="out of reach")
