"""Execution under PyBullet position control: tracking, the step hook, feed-forward, a TCP offset,
another arm, the TCP speed against the plan, the motors' torques."""

from __future__ import annotations

import numpy as np
import pytest
from robot_cases import KUKA, XARM, rim_loop, sample_loop, solved_rim

from cell.arm import fk
from cell.execute import TrackingLog, execute, torque_demand
from cell.ik import JointTrajectory, solve_ik
from cell.station import CellLayout, load_station
from cell.toolframes import nozzle_down
from cell.world import World


@pytest.fixture(scope="module")
def station():
    """The default station in DIRECT mode and the synthetic rim solved once (nozzle down)."""
    with World() as w:
        arm, jt = solved_rim(w)
        yield w, arm, jt


def test_execution_tracks_the_rim_and_calls_the_hook_every_step(station):
    w, arm, jt = station
    calls = []
    log = execute(w, arm, jt, on_step=lambda i, t, p, r, v: calls.append((i, t, p, r, v)))
    n = len(log.t_s)
    assert n == round(jt.duration / w.timestep_s) and len(calls) == n
    i, t, p, r, v = calls[n // 2]
    assert i == n // 2 and t == pytest.approx(log.t_s[i]) and p.shape == v.shape == (3,)
    np.testing.assert_allclose(p, log.tcp_mm[i])
    np.testing.assert_allclose(r, log.tcp_rot[i], atol=1e-6)
    assert log.error_max_mm < 0.1 and log.error_mean_mm < 0.05
    assert log.orientation_error_deg.max() < 0.1
    cruise = log.speed_mm_s[(log.t_s > 0.5) & (log.t_s < log.t_s[-1] - 0.5)]
    assert abs(cruise.mean() - 100.0) < 0.5 and cruise.max() < 102.0
    assert log.speed_mm_s[-1] < 5.0  # ends at rest
    # off the plan by 3.7 % at most: in its first 5 ms, where the arm, let go at rest under
    # gravity, sags 4-5 mm/s before its servos catch it (0.7 % with velocity gain 1)
    assert log.speed_error_max < 0.04 and log.summary()["speed_error_max"] == log.speed_error_max
    assert log.speed_deviation[log.t_s > 0.02].max() < 0.01


def test_feedforward_off_lags_by_speed_over_loop_gain(station):
    w, arm, jt = station
    log = execute(w, arm, jt, feedforward=False, velocity_gain=1.0, position_gain_1_s=100.0)
    cruise = log.error_mm[(log.t_s > 1.0) & (log.t_s < log.t_s[-1] - 1.0)]
    assert cruise.mean() == pytest.approx(100.0 / 100.0, rel=0.1)  # v / Kv = 1 mm


def test_kuka_iiwa_with_a_nozzle_on_its_flange_swaps_in(world):
    # a 150 mm nozzle on the bare flange, turned 30 deg about it; the base across from the
    # station (the wrist works above the tip)
    layout = CellLayout(base_position_mm=(800.0, -600.0, 0.0))
    arm = load_station(world, layout, KUKA, "lbr_iiwa_link_7", tcp_offset_mm=(0.0, 0.0, 150.0),
                       tcp_rpy_deg=(0.0, 0.0, 30.0))
    assert arm.dof == 7
    t, pos, _ = sample_loop(rim_loop()[0])
    p_w, r_w = layout.sole_to_world(pos + [0.0, 0.0, 20.0], nozzle_down(len(pos)))
    jt = solve_ik(arm, p_w, r_w, t_s=t)
    assert jt.position_residual_mm.max() <= 0.05 and jt.orientation_residual_deg.max() <= 0.1
    assert np.all(jt.q_rad >= arm.lower_rad) and np.all(jt.q_rad <= arm.upper_rad)
    calls = []
    log = execute(world, arm, jt, on_step=lambda i, t, p, r, v: calls.append((p, r)))
    assert log.error_max_mm < 0.1 and log.speed_deviation[log.t_s > 0.02].max() < 0.01
    # the log and the hook see the nozzle tip, not the flange: FK with the offset, at the end
    tip, rot = fk(arm, arm.joints())
    np.testing.assert_allclose(log.tcp_mm[-1], tip[0], atol=1e-6)
    np.testing.assert_allclose(calls[-1][0], tip[0], atol=1e-6)
    np.testing.assert_allclose(calls[-1][1], rot[0], atol=1e-6)
    np.testing.assert_allclose(log.tcp_rot[-1], rot[0], atol=1e-6)
    # and its velocity is the tip's: the measured speed follows the plan at cruise
    cruise = log.speed_mm_s[(log.t_s > 0.5) & (log.t_s < log.t_s[-1] - 0.5)]
    assert abs(cruise.mean() - 100.0) < 0.5


def test_speed_off_the_plan_is_measured_over_20_ms():
    t = np.arange(1, 2001) * 1e-3
    cmd = np.column_stack([100.0 * t, np.zeros((len(t), 2))])  # 100 mm/s along x
    shake = 5.0 * np.sin(2 * np.pi * 100 * t)  # a 100 Hz shake of 5 mm/s amplitude...
    pos = cmd.copy()
    vel = np.column_stack([100.0 + shake, np.zeros((len(t), 2))])
    rot = np.broadcast_to(np.eye(3), (len(t), 3, 3))
    log = TrackingLog(t, pos, rot, vel, cmd, rot, 1.0)
    assert log.cmd_speed_mm_s[1000] == pytest.approx(100.0)
    # ...averages out over 20 ms (two periods), but in the first and last 10 ms where the
    # window is cut short
    assert log.speed_deviation[10:-10].max() < 0.001 and log.speed_deviation.max() < 0.02
    slow = TrackingLog(t, pos, rot, vel * 0.9, cmd, rot, 1.0)  # 10 % slow, steadily
    assert slow.speed_error_max == pytest.approx(0.1, abs=0.01)


def test_torque_demand_names_the_motors_a_trajectory_asks_too_much_of(world):
    arm = load_station(world, CellLayout(base_position_mm=(800.0, -400.0, 0.0)), XARM, "link6",
                       tcp_offset_mm=(0.0, 0.0, 100.0))
    q0 = np.array([0.35, 0.73, -1.4, -3.2, -0.7, 5.1])  # the arm out over the station

    def swing(duration_s):
        """Joint 1 swings 0.5 rad and back over ``duration_s`` (a raised cosine), 1 kHz."""
        t = np.arange(0.0, duration_s, 1e-3)
        q = np.tile(q0, (len(t), 1))
        q[:, 0] += 0.25 * (1 - np.cos(2 * np.pi * t / duration_s))
        n = len(t)
        return JointTrajectory(t, q, arm.joint_names, np.zeros((n, 3)), np.tile(np.eye(3), (n, 1, 1)),
                               np.zeros(n), np.zeros(n), arm.velocity_limit)

    calm = torque_demand(arm, swing(2.0))
    assert calm.ratio.max() < 0.5 and calm.warnings(arm.joint_names) == ()
    assert calm.acceleration_rad_s2[0] == pytest.approx(0.25 * (2 * np.pi / 2.0) ** 2, rel=0.01)
    sharp = torque_demand(arm, swing(0.1))  # 1000 rad/s^2: a knot's corner, as the IK gives it
    (line,) = sharp.warnings(arm.joint_names)
    assert sharp.ratio[0] > 1 and sharp.ratio.argmax() == 0
    assert line.startswith("motor torque: the plan needs more than the motors give: 'joint1'")
    assert np.all(arm.joints() == arm.reference_rad)  # the arm is left as it was
