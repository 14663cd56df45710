"""Execution: a joint trajectory run on the arm under PyBullet position control -> TrackingLog.

At every 1 ms physics step the joint targets are the trajectory interpolated there (with the
velocity feed-forward), the motors are limited to the URDF efforts, and the TCP is read once:
:class:`TrackingLog` holds the actual and commanded TCP in the world frame, mm. The stepping loop
itself is :meth:`cell.world.World.run_position_control`. A 7.3 s rim executes at about 40x real
time (CPU time) here, in 1.5x the time of a bare ``stepSimulation`` loop of the same world
(``benchmarks/bench_robot.py``).
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

from .arm import Arm
from .checks import check_number
from .errors import InputError
from .ik import JointTrajectory
from .profile import RobotProfile
from .world import World

__all__ = ["TrackingLog", "StepHook", "execute", "SPEED_WINDOW_S", "TorqueDemand",
           "torque_demand"]

logger = logging.getLogger(__name__)

SPEED_WINDOW_S = 0.02
"""The window in [s] over which measured and planned TCP speeds are compared."""


@dataclass(frozen=True)
class TrackingLog:
    """What the arm did under position control, one row per 1 ms physics step.

    Attributes:
        t_s: (M,) time at the end of each step in [s].
        tcp_mm: (M, 3) actual TCP position, world frame, mm.
        tcp_rot: (M, 3, 3) actual TCP rotation, world frame.
        tcp_vel_mm_s: (M, 3) actual TCP velocity in [mm/s].
        cmd_mm: (M, 3) commanded TCP position (the IK targets interpolated), mm.
        cmd_rot: (M, 3, 3) commanded TCP rotation.
        wall_s: wall-clock time of the stepping loop in [s].
    """

    t_s: np.ndarray
    tcp_mm: np.ndarray
    tcp_rot: np.ndarray
    tcp_vel_mm_s: np.ndarray
    cmd_mm: np.ndarray
    cmd_rot: np.ndarray
    wall_s: float

    @property
    def error_mm(self) -> np.ndarray:
        """(M,) tracking error |actual - commanded TCP| in mm."""
        return np.linalg.norm(self.tcp_mm - self.cmd_mm, axis=1)

    @property
    def error_mean_mm(self) -> float:
        return float(self.error_mm.mean())

    @property
    def error_max_mm(self) -> float:
        return float(self.error_mm.max())

    @property
    def orientation_error_deg(self) -> np.ndarray:
        """(M,) angle between actual and commanded TCP rotation in degrees."""
        rel = np.einsum("nji,njk->nik", self.cmd_rot, self.tcp_rot)
        return np.degrees(Rotation.from_matrix(rel).magnitude())

    @property
    def speed_mm_s(self) -> np.ndarray:
        """(M,) actual TCP speed in [mm/s]."""
        return np.linalg.norm(self.tcp_vel_mm_s, axis=1)

    @property
    def cmd_speed_mm_s(self) -> np.ndarray:
        """(M,) commanded TCP speed in [mm/s]: the plan as the IK targets give it, over each
        step (the measured velocity at a step's end is the one the step moved with: PyBullet's
        integrator is semi-implicit), from the plan's position at the previous step's end."""
        n = len(self.t_s)
        if n < 2:
            return np.zeros(n)
        step = np.diff(self.cmd_mm, axis=0) / np.diff(self.t_s)[:, None]
        return np.linalg.norm(np.vstack([step[:1], step]), axis=1)

    @property
    def speed_deviation(self) -> np.ndarray:
        """(M,) how far the measured TCP speed is off the plan's, as a fraction of the plan's top
        speed, both averaged over :data:`SPEED_WINDOW_S` (a servo that chatters shows here: the
        TCP shakes along the path while its position error stays small).

        The window: at the cell's 100 mm/s, 20 ms is 2 mm of path, about half the bead's width,
        so what it smooths away does not show in the bead; what is left is what the glue sees
        (speed-synchronised flow follows the measured speed). Unsmoothed, one 1 ms step at a
        knot, where the plan's tool rotation turns a corner, reads up to 20 % off with servos
        that follow the velocity fully."""
        from scipy.ndimage import uniform_filter1d

        cmd = self.cmd_speed_mm_s
        top = float(cmd.max()) if len(cmd) else 0.0
        if top <= 0:
            return np.zeros(len(cmd))
        n = len(cmd)
        dt = float(self.t_s[1] - self.t_s[0]) if n > 1 else 1.0
        w = max(1, min(n, int(round(SPEED_WINDOW_S / dt))))
        return np.abs(uniform_filter1d(self.speed_mm_s, w, mode="nearest")
                      - uniform_filter1d(cmd, w, mode="nearest")) / top

    @property
    def speed_error_max(self) -> float:
        """Largest :attr:`speed_deviation` over the run (fraction of the plan's top speed)."""
        d = self.speed_deviation
        return float(d.max()) if len(d) else 0.0

    @property
    def real_time_factor(self) -> float:
        """Simulated time / wall time of the stepping loop."""
        return float(self.t_s[-1] / max(self.wall_s, 1e-12))

    def summary(self) -> dict:
        """Headline figures: tracking error mean/max (mm), orientation max (deg), speed (mm/s),
        the speed's deviation from the plan (fraction of the plan's top speed)."""
        sp = self.speed_mm_s
        return {"steps": len(self.t_s), "duration_s": float(self.t_s[-1]),
                "error_mean_mm": self.error_mean_mm, "error_max_mm": self.error_max_mm,
                "orientation_error_max_deg": float(self.orientation_error_deg.max()),
                "speed_mean_mm_s": float(sp.mean()), "speed_max_mm_s": float(sp.max()),
                "planned_speed_max_mm_s": float(self.cmd_speed_mm_s.max()),
                "speed_error_max": self.speed_error_max,
                "real_time_factor": self.real_time_factor}


@dataclass(frozen=True)
class TorqueDemand:
    """The joint torques a joint trajectory asks of the arm's motors (inverse dynamics).

    Attributes:
        ratio: (dof,) the largest |torque| / effort limit of each joint over the samples looked
            at (> 1: the motor cannot give it, and the joint lags there).
        sample: (dof,) the sample of each joint's largest ratio.
        torque_nm: (dof,) the torque there, N m.
        acceleration_rad_s2: (dof,) the largest |joint acceleration| of each joint, rad/s^2.
    """

    ratio: np.ndarray
    sample: np.ndarray
    torque_nm: np.ndarray
    acceleration_rad_s2: np.ndarray

    def warnings(self, joint_names) -> tuple[str, ...]:
        """One line naming the joints whose motors the trajectory asks more of than they give."""
        over = np.flatnonzero(self.ratio > 1.0)
        if not len(over):
            return ()
        which = ", ".join(f"'{joint_names[j]}' {abs(self.torque_nm[j]):.0f} N m "
                          f"({self.ratio[j]:.1f}x its limit, sample {int(self.sample[j])})"
                          for j in over[np.argsort(-self.ratio[over], kind="stable")])
        return (f"motor torque: the plan needs more than the motors give: {which}; its joint "
                f"accelerations reach {self.acceleration_rad_s2.max():.0f} rad/s², and the TCP "
                "lags the plan there",)


def torque_demand(arm: Arm, joint_traj: JointTrajectory, *, stride: int = 10,
                  peaks: int = 50) -> TorqueDemand:
    """The torques a joint trajectory needs, by inverse dynamics at every ``stride``-th sample
    and at the ``peaks`` samples of largest joint acceleration (where a torque peaks).

    Cost: one PyBullet inverse-dynamics call (~50 us) per sample looked at: 0.04 s for the
    default cycle.
    """
    q = joint_traj.q_rad
    n = len(q)
    if n < 3:
        z = np.zeros(arm.dof)
        return TorqueDemand(z, z.astype(int), z, z)
    qd = joint_traj.velocities()
    qdd = np.gradient(qd, joint_traj.t_s, axis=0)
    load = np.abs(qdd).max(axis=1)
    picks = np.unique(np.concatenate([np.arange(0, n, stride),
                                      np.argsort(load, kind="stable")[-peaks:]]))
    infos = arm.world.joint_infos(arm.body)
    dofs = [j.index for j in infos if j.kind not in ("fixed",)]
    slots = [dofs.index(j) for j in arm.joint_indices]
    others = [k for k in range(len(dofs)) if k not in slots]
    rest = arm.joints()
    full = np.zeros((3, len(dofs)))
    if others:  # joints off the chain (a gripper's fingers) hold where they are
        full[0, others] = arm.world.joint_positions(arm.body, [dofs[k] for k in others])
    ratio = np.zeros(arm.dof)
    sample = np.zeros(arm.dof, dtype=int)
    torque = np.zeros(arm.dof)
    for k in picks.tolist():
        full[0, slots], full[1, slots], full[2, slots] = q[k], qd[k], qdd[k]
        tau = arm.world.inverse_dynamics(arm.body, *full)[slots]
        r = np.abs(tau) / arm.effort_limit
        better = r > ratio
        ratio[better], sample[better], torque[better] = r[better], k, tau[better]
    arm.set_joints(rest)
    return TorqueDemand(ratio, sample, torque, np.abs(qdd).max(axis=0))


StepHook = Callable[[int, float, np.ndarray, np.ndarray, np.ndarray], None]


def execute(world: World, arm: Arm, joint_traj: JointTrajectory, *,
            on_step: StepHook | None = None,
            position_gain_1_s: float = RobotProfile.position_gain_1_s,
            velocity_gain: float = RobotProfile.velocity_gain, feedforward: bool = True,
            realtime: bool = False) -> TrackingLog:
    """Run a joint trajectory on the arm under PyBullet position control at the world's step.

    The arm is reset to the first sample at rest; then at every physics step the joint targets
    are the trajectory interpolated at the step's start (and, with ``feedforward``, the target
    velocities its mean velocity over the step), with motor forces up to the URDF effort
    limits. After every step the TCP is read once (one ``getLinkState`` with velocity) and
    ``on_step`` is called.

    Args:
        world: the world (its ``timestep_s`` is the control period, 1 ms by default).
        arm: the arm, loaded in ``world``.
        joint_traj: from :func:`cell.ik.solve_ik`.
        on_step: ``on_step(i, t_s, tcp_pos_mm (3,), tcp_rot (3, 3), tcp_vel_mm_s (3,))`` after
            step i (0-based; t_s = (i + 1) * timestep).
        position_gain_1_s: position loop gain in [1/s] (industrial servos: 30-150 /s); PyBullet's
            per-step ``positionGain`` is this times the time step. Default: the robot
            profile's (:class:`cell.profile.RobotProfile`).
        velocity_gain: PyBullet's ``velocityGain`` (1: track the target velocity fully).
        feedforward: give the motors the trajectory's joint velocities as targets.
        realtime: sleep to keep pace with the wall clock (for ``--gui``).

    Returns:
        TrackingLog.

    Raises:
        InputError: the trajectory is not for this arm, or a gain is not positive.
    """
    if arm.world is not world:
        raise InputError("the arm was loaded in another world")
    if joint_traj.q_rad.shape[1] != arm.dof or tuple(joint_traj.joint_names) != arm.joint_names:
        raise InputError(f"the joint trajectory is for joints {joint_traj.joint_names}, "
                         f"the arm has {arm.joint_names}")
    check_number(position_gain_1_s, "position_gain_1_s", positive=True)
    check_number(velocity_gain, "velocity_gain", low=0.0)
    dt = world.timestep_s
    kp = position_gain_1_s * dt
    if kp > 1.0:
        raise InputError(f"position_gain_1_s {position_gain_1_s} exceeds 1 / timestep "
                         f"({1 / dt:.0f} /s): the loop would overshoot every step")
    t = joint_traj.t_s - joint_traj.t_s[0]
    m = max(1, int(round(t[-1] / dt)))
    ts = np.arange(1, m + 1) * dt
    # PyBullet's motor asks for the velocity after the step v* + kp (q* - q_now) / dt: so the
    # position target is the trajectory at the step's start and the velocity target the
    # trajectory's mean velocity over the step; the arm then lands on q(t_end).
    q_all = np.column_stack([np.interp(np.arange(m + 1) * dt, t, joint_traj.q_rad[:, k])
                             for k in range(arm.dof)])
    qc = q_all[:-1]
    qd = np.diff(q_all, axis=0) / dt if feedforward else np.zeros_like(qc)
    cmd = np.column_stack([np.interp(ts, t, joint_traj.tcp_mm[:, k]) for k in range(3)])
    cmd_rot = (Slerp(t, Rotation.from_matrix(joint_traj.tcp_rot))(np.clip(ts, 0, t[-1]))
               .as_matrix() if len(t) > 1 else np.repeat(joint_traj.tcp_rot, m, axis=0))

    arm.set_joints(joint_traj.q_rad[0])
    offset = arm.tcp_offset_mm if np.any(arm.tcp_offset_mm) else None
    turn = None if np.allclose(arm.tcp_rotation, np.eye(3), atol=0) else arm.tcp_rotation
    pos, quat, vel, wall = world.run_position_control(
        arm.body, arm.joint_indices, arm.tool_index, qc, qd, arm.effort_limit, kp,
        velocity_gain, on_step=on_step, realtime=realtime, point_mm=offset, point_rotation=turn)
    log = TrackingLog(ts, pos, Rotation.from_quat(quat).as_matrix(), vel, cmd, cmd_rot, wall)
    logger.info("executed %d steps (%.2f s) in %.2f s wall (%.0fx real time); tracking error "
                "mean %.3f mm, max %.3f mm", m, ts[-1], wall, log.real_time_factor,
                log.error_mean_mm, log.error_max_mm)
    return log
