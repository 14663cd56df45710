"""Inverse kinematics along a TCP trajectory: :func:`solve_ik` -> :class:`JointTrajectory`.

IK is damped least squares on PyBullet's analytic Jacobian, warm-started from the previous sample
extrapolated linearly, so a sample at 1 kHz costs about one Newton step (1.5 FK calls). Measured
against PyBullet's own ``calculateInverseKinematics`` (null-space mode, called again until the
same residual is met) on a 7,300-sample rim: about 2.5x faster (~21 k vs ~8.5 k samples per CPU
second here); ``benchmarks/bench_robot.py`` prints both.

This module and :mod:`cell.world` are the only ones that import PyBullet. The solver works at
PyBullet's scale, metres and radians, for two reasons: its inner loop calls PyBullet's FK and
Jacobian directly, because through World's mm-valued methods (``set_joint_positions`` +
``link_poses``) one FK call costs 11-16 us against 6.3 us, which would make the IK 16-30 %
slower from the FK calls alone (``benchmarks/bench_robot.py``); and the damped least squares weighs
1 m of position error as 1 rad of orientation error (its ``damping`` is in those units).
Targets come in and residuals go out in mm.
"""

from __future__ import annotations

import dataclasses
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
    """Rotation vector of a 3x3 rotation (fast for small angles; scipy near pi)."""
    v = 0.5 * np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    c = 0.5 * (r[0, 0] + r[1, 1] + r[2, 2] - 1.0)
    s = math.sqrt(v @ v)
    if c < -0.9:
        return Rotation.from_matrix(r).as_rotvec()
    if s < 1e-12:
        return v
    return v * (math.atan2(s, c) / s)


def _rotvecs(r: np.ndarray) -> np.ndarray:
    """(N, 3) rotation vectors of (N, 3, 3) rotations (:func:`_rotvec`, batched)."""
    v = 0.5 * np.stack([r[:, 2, 1] - r[:, 1, 2], r[:, 0, 2] - r[:, 2, 0], r[:, 1, 0] - r[:, 0, 1]],
                       axis=1)
    c = 0.5 * (np.trace(r, axis1=1, axis2=2) - 1.0)
    s = np.sqrt(np.einsum("ij,ij->i", v, v))
    out = v * np.where(s < 1e-12, 1.0, np.arctan2(s, c) / np.maximum(s, 1e-300))[:, None]
    far = c < -0.9
    if far.any():
        out[far] = Rotation.from_matrix(r[far]).as_rotvec()
    return out


class _Kinematics:
    """PyBullet's FK and world-frame Jacobian of the arm's TCP at joint values q, in metres.

    The IK's inner loop: PyBullet's functions are bound once and called directly (see the
    module docstring for why not through :class:`cell.world.World`).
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
        self._chain: tuple | None = None  # read on the first batched FK (:meth:`poses`)

    def poses(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """TCP poses at joint values q (N, dof), world frame: ((N, 3) m, (N, 3, 3)), batched
        (:meth:`fk` without the Jacobians)."""
        p, r, _ = self._fk(q, jacobian=False)
        return p, r

    def fk(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """TCP poses and Jacobians at joint values q (N, dof), world frame, batched: ((N, 3) m,
        (N, 3, 3), (N, 6, dof) with linear rows in m/rad and angular rows in rad/rad).

        The chain is the URDF's (joint origins and axes from its XML, in double precision, on
        the arm's base pose), composed in numpy with every joint turned about its frame's z axis;
        each joint's Jacobian column comes from that axis z and the joint's origin o:
        (z x (p - o), z) for a turn, (z, 0) for a shift. 7 300 samples of the Indy7 in ~13 ms with
        their Jacobians, where :meth:`pose` one by one takes ~116 ms (it resets the joints and
        asks PyBullet for the link state each time; ``benchmarks/bench_robot.py``). It agrees with
        yourdfpy's FK of the same URDF to 1e-12 mm; PyBullet's own FK is up to 1e-4 mm off both
        (it turns joints in single precision): ``tests/test_ik.py::test_batched_fk_is_pybullets_fk``.
        """
        p, r, jac = self._fk(q, jacobian=True)
        assert jac is not None
        return p, r, jac

    def _fk(self, q: np.ndarray, jacobian: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        if self._chain is None:
            self._chain = self._read_chain()
        fixed, prismatic, tail = self._chain
        n, dof = q.shape
        t = np.empty((n, 4, 4))
        z, o = np.empty((n, dof, 3)), np.empty((n, dof, 3))
        for j in range(dof):
            t = np.broadcast_to(fixed[0], (n, 4, 4)).copy() if j == 0 else t @ fixed[j]
            if prismatic[j]:  # a shift along the frame's z
                t[:, :3, 3] += q[:, j, None] * t[:, :3, 2]
            else:  # a turn about it: t @ Rz(q), by mixing t's first two columns
                c, s = np.cos(q[:, j, None]), np.sin(q[:, j, None])
                x, y = t[:, :3, 0].copy(), t[:, :3, 1].copy()
                t[:, :3, 0], t[:, :3, 1] = c * x + s * y, c * y - s * x
            z[:, j], o[:, j] = t[:, :3, 2], t[:, :3, 3]
        t = t @ tail
        p = t[:, :3, 3]
        if not jacobian:
            return p, t[:, :3, :3], None
        jac = np.empty((n, 6, dof))
        d = p[:, None] - o  # (np.cross costs ~25 us a call at any size: written out)
        jac[:, 0] = z[..., 1] * d[..., 2] - z[..., 2] * d[..., 1]
        jac[:, 1] = z[..., 2] * d[..., 0] - z[..., 0] * d[..., 2]
        jac[:, 2] = z[..., 0] * d[..., 1] - z[..., 1] * d[..., 0]
        jac[:, 3:] = np.swapaxes(z, 1, 2)
        if any(prismatic):
            shift = np.asarray(prismatic)
            jac[:, :3, shift], jac[:, 3:, shift] = np.swapaxes(z[:, shift], 1, 2), 0.0
        return p, t[:, :3, :3], jac

    def _read_chain(self) -> tuple[list[np.ndarray], list[bool], np.ndarray]:
        """The chain from the URDF's XML: ``(fixed, prismatic, tail)``, with ``fixed[j]`` (4, 4)
        the transform from joint j-1's frame (the base's pose for j = 0) to joint j's, turned so
        that the joint moves about or along z; ``tail`` from the last joint's frame to the TCP."""
        from .profile import movable_chain, urdf_joint_origins, urdf_tree

        arm = self.arm
        _, parent = urdf_tree(arm.urdf)
        origins = urdf_joint_origins(arm.urdf)
        chain, link = [], arm.tool_link
        while link in parent:  # tool to root
            name, kind, link = parent[link]
            chain.append((name, kind))
        assert movable_chain(parent, arm.tool_link) == tuple(arm.joint_names), "chain mismatch"
        acc = np.eye(4)  # the URDF's root link frame in the world
        acc[:3, :3] = Rotation.from_quat(arm.base_orientation_xyzw).as_matrix()
        acc[:3, 3] = to_m(arm.base_position_mm)
        fixed, prismatic = [], []
        for name, kind in reversed(chain):
            xyz, rpy, axis = origins[name]
            step = np.eye(4)
            step[:3, :3] = Rotation.from_euler("xyz", rpy).as_matrix()  # URDF: Rz(y) Ry(p) Rx(r)
            step[:3, 3] = xyz
            acc = acc @ step
            if kind in ("revolute", "continuous", "prismatic"):
                turn = np.eye(4)  # a rotation taking z to the axis
                turn[:3, :3] = Rotation.align_vectors([axis], [[0.0, 0.0, 1.0]])[0].as_matrix()
                fixed.append(acc @ turn)
                prismatic.append(kind == "prismatic")
                acc = turn.T
        tcp = np.eye(4)
        tcp[:3, :3], tcp[:3, 3] = self.r_tcp, self.offset
        return fixed, prismatic, acc @ tcp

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
    """Damped least squares from q toward the pose (p_t, r_t); returns (q, e_p, e_o, iters).

    For a redundant arm, ``pull`` (:func:`limit_pull`, with a cap: the most each joint may move
    in one step, rad) moves the posture toward mid-range in the Jacobian's null space, which
    changes nothing at the TCP: a 7-axis arm keeps its margin to the joint limits around a
    closed loop instead of drifting into one. The first step takes ``pull_gain`` of the way (one
    sample's share of :data:`NULL_SPACE_TAU_S`), within the cap; ``relax`` more steps are taken,
    a twentieth of the way each, even once the tolerances are met (a start settling into its
    posture at a fixed target).
    """
    lam2 = damping * damping
    for it in range(max_iter + relax + 1):
        p, r = kin.pose(q)
        e = np.concatenate([p_t - p, _rotvec(r_t @ r.T)])
        ep, eo = math.sqrt(e[:3] @ e[:3]), math.sqrt(e[3:] @ e[3:])
        if (ep <= tol_m and eo <= tol_rad and it >= relax) or it == max_iter + relax:
            return q, ep, eo, it
        j = kin.jacobian(q)
        j_pinv = j.T @ np.linalg.inv(j @ j.T + lam2 * np.eye(6))
        dq = j_pinv @ e
        gain = 0.05 if it < relax else pull_gain if it == 0 else 0.0
        if pull is not None and gain > 0:
            g = pull[1] * (pull[0] - q)
            null = gain * (g - j_pinv @ (j @ g))
            if it >= relax and pull[2] is not None:
                null *= min(1.0, float(np.min(pull[2] / np.maximum(np.abs(null), 1e-300))))
            dq += null
        step = np.abs(dq).max()
        if step > max_step:
            dq *= max_step / step
        q = np.clip(q + dq, lo, hi)
    raise AssertionError("unreachable")  # pragma: no cover


def _newton_batch(kin: _Kinematics, p_t, r_t, q, lo, hi, tol_m, tol_rad, max_iter, damping,
                  max_step, pull=None, pull_gain=0.0, relax=0):
    """:func:`_newton` for N poses at once, on the numpy FK (:meth:`_Kinematics.fk`): targets
    ``p_t`` (N, 3) or (3,) m and ``r_t`` (N, 3, 3) or (3, 3), seeds ``q`` (N, dof); each row
    takes the steps :func:`_newton` would take it, and stops when it meets the tolerances.
    Returns (q (N, dof), e_p (N,) m, e_o (N,) rad, iterations (N,)).

    Per row it is slower than :func:`_newton` for a handful of rows (a numpy FK call costs
    ~0.1 ms at any N up to ~100) and much faster for many: the joint path's IK on a 2 000-point
    grid is 5.5x faster with it (``benchmarks/bench_robot.py``, "grid IK")."""
    q = np.array(q, dtype=float)
    n = len(q)
    p_t, r_t = np.broadcast_to(p_t, (n, 3)), np.broadcast_to(r_t, (n, 3, 3))
    ep, eo, iters = np.zeros(n), np.zeros(n), np.zeros(n, dtype=int)
    act = np.arange(n)
    lam2 = damping * damping * np.eye(6)
    for it in range(max_iter + relax + 1):
        if not act.size:
            break
        p, r, j = kin.fk(q[act])
        e = np.concatenate([p_t[act] - p, _rotvecs(r_t[act] @ np.swapaxes(r, 1, 2))], axis=1)
        ep[act] = np.linalg.norm(e[:, :3], axis=1)
        eo[act] = np.linalg.norm(e[:, 3:], axis=1)
        iters[act] = it
        going = ((ep[act] > tol_m) | (eo[act] > tol_rad) | (it < relax)) & (it < max_iter + relax)
        act, e, j = act[going], e[going], j[going]
        jt = np.swapaxes(j, 1, 2)
        a = j @ jt + lam2
        dq = (jt @ np.linalg.solve(a, e[..., None]))[..., 0]
        gain = 0.05 if it < relax else pull_gain if it == 0 else 0.0
        if pull is not None and gain > 0:
            g = pull[1] * (pull[0] - q[act])
            null = gain * (g - (jt @ np.linalg.solve(a, j @ g[..., None]))[..., 0])
            if it >= relax and pull[2] is not None:
                null *= np.minimum(1.0, np.min(pull[2] / np.maximum(np.abs(null), 1e-300),
                                               axis=1))[:, None]
            dq += null
        dq *= np.minimum(1.0, max_step / np.maximum(np.abs(dq).max(axis=1), 1e-300))[:, None]
        q[act] = np.clip(q[act] + dq, lo, hi)
    return q, ep, eo, iters


def _first_guess(kin: _Kinematics, p_t, r_t, q_home, lo, hi, damping, opts):
    """A seed for the first sample: PyBullet's IK from the home pose (it picks natural postures
    from far away), else small steps from home so that DLS follows a continuous path instead
    of jumping (e.g. through a half-turn flip of the flange)."""
    q, ep, eo, _ = _pybullet_ik(kin, p_t, r_t, q_home, lo, hi, 1e-3, 1e-2, 10, opts)
    if ep <= 1e-3 and eo <= 1e-2:
        return q
    q = q_home
    p0, r0 = kin.pose(q)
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
    at once on the URDF's FK in numpy (:func:`_newton_batch`).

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
        method: ``"dls"`` (damped least squares on PyBullet's Jacobian, the default: fastest,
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
            j = kin.jacobian(q)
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


def singularity(jacobian: np.ndarray) -> float:
    """Smallest over largest singular value of a (6, dof) Jacobian (m/rad and rad/rad rows):
    0 at a singularity, up to 1 when every direction is as easy as every other."""
    sv = np.linalg.svd(jacobian, compute_uv=False)
    return float(sv[-1] / sv[0]) if sv[0] > 0 else 0.0


def _fail(kin, k, p_mm, r_t, q, ep, eo, tol_m, tol_rad, damping, seed=None):
    """Raise the ReachError that names why sample k was not met at the final iterate q: a
    singular start configuration (``seed``, for the first sample), a joint limit only if a
    joint at its limit is one the step needs to move further out, a singularity, the
    orientation, or the reach."""
    arm = kin.arm
    at = f"sample {k} at ({p_mm[0]:.1f}, {p_mm[1]:.1f}, {p_mm[2]:.1f}) mm"
    res = f"residual {ep / M_PER_MM:.3g} mm / {eo / _DEG:.3g} deg"
    if seed is not None:
        ratio = singularity(kin.jacobian(np.asarray(seed, dtype=float)).copy())
        if ratio < SINGULAR_RATIO:
            raise ReachError(f"{at}: singular start: the home configuration "
                             f"{np.round(seed, 3).tolist()} rad is singular (singular value "
                             f"ratio {ratio:.1e}), so the IK cannot leave it toward the path "
                             f"({res}); give another home or let the start be searched "
                             "(no home)", index=k, reason="singular")
    p, r = kin.pose(q)
    e = np.concatenate([to_m(p_mm) - p, _rotvec(r_t @ r.T)])
    j = kin.jacobian(q).copy()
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
