"""The robot station: URDF models, FK (PyBullet vs yourdfpy), nozzle frames, IK, execution, CLI."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pybullet_data
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from cell.cli import main
from cell.errors import InputError, OutputExistsError, ReachError, RobotModelError
from cell.io import read_csv
from cell.robot import (
    DEFAULT_URDF,
    CellLayout,
    check_reach,
    execute,
    fk,
    fk_yourdfpy,
    load_arm,
    load_station,
    nozzle_down,
    solve_ik,
    tool_rotations,
)
from cell.world import World

KUKA = os.path.join(pybullet_data.getDataPath(), "kuka_iiwa", "model.urdf")
LAYOUT = CellLayout()


# -- problem factories ----------------------------------------------------------------------------
def rim_loop(a=145.0, b=52.5, z=25.0, p=4.0, n=400):
    """A 290 x 105 mm rounded rectangle (superellipse |x/a|^p + |y/b|^p = 1) at height z in the
    sole frame, counter-clockwise from the heel (-a, 0): (n, 3) points, tangents, normals (up)."""
    th = np.linspace(0, 2 * np.pi, n, endpoint=False) + np.pi
    c, s = np.cos(th), np.sin(th)
    pts = np.column_stack([a * np.sign(c) * np.abs(c) ** (2 / p),
                           b * np.sign(s) * np.abs(s) ** (2 / p), np.full(n, z)])
    tan = np.roll(pts, -1, axis=0) - np.roll(pts, 1, axis=0)
    tan /= np.linalg.norm(tan, axis=1, keepdims=True)
    return pts, tan, np.tile([0.0, 0.0, 1.0], (n, 1))


def sample_loop(loop, speed=100.0, accel=1000.0, rate=1000.0):
    """The closed loop traversed at ``speed`` (mm/s) with raised-cosine ramps from and to rest,
    sampled at ``rate``: (t (N,), positions (N, 3), knot phase (N,))."""
    closed = np.vstack([loop, loop[:1]])
    s = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    ramp = 2 * speed / accel
    total = s[-1] / speed + ramp
    t = np.arange(0.0, total, 1 / rate)

    def ramp_dist(u):
        return speed * ramp * (u - np.sin(np.pi * u) / np.pi) / 2

    d = np.where(t < ramp, ramp_dist(np.clip(t / ramp, 0, 1)), speed * (t - ramp / 2))
    d = np.where(t > total - ramp, s[-1] - ramp_dist(np.clip((total - t) / ramp, 0, 1)), d)
    pos = np.column_stack([np.interp(d, s, closed[:, k]) for k in range(3)])
    return t, pos, np.interp(d, s, np.arange(len(closed)))


@pytest.fixture(scope="module")
def station():
    """The default station in DIRECT mode and the synthetic rim solved once (nozzle down)."""
    with World() as w:
        arm = load_station(w)
        t, pos, phase = sample_loop(rim_loop()[0])
        p_w, r_w = LAYOUT.sole_to_world(pos, nozzle_down(len(pos)))
        jt = solve_ik(arm, p_w, r_w, t_s=t)
        yield w, arm, jt


# -- models and FK -------------------------------------------------------------------------------
@pytest.mark.parametrize("urdf, tool", [(DEFAULT_URDF, "tcp"), (KUKA, "lbr_iiwa_link_7")])
def test_fk_pybullet_agrees_with_yourdfpy(world, rng, urdf, tool):
    quat = Rotation.from_euler("xyz", [10, -20, 70], degrees=True).as_quat()
    arm = load_arm(world, urdf, tool, (123.0, -456.0, 78.0), quat)
    lo = np.where(np.isfinite(arm.lower_rad), arm.lower_rad, -np.pi)
    hi = np.where(np.isfinite(arm.upper_rad), arm.upper_rad, np.pi)
    q = rng.uniform(lo, hi, (60, arm.dof))
    p_pb, r_pb = fk(arm, q)
    p_yd, r_yd = fk_yourdfpy(arm, q)
    assert np.abs(p_pb - p_yd).max() <= 1e-3  # 1e-6 m, in mm
    assert np.abs(r_pb - r_yd).max() <= 1e-6


def test_arm6_model_is_indy7_class(world):
    arm = load_arm(world)
    assert arm.dof == 6 and arm.joint_names == tuple(f"joint{k}" for k in range(1, 7))
    np.testing.assert_allclose(np.degrees(arm.upper_rad), [175] * 5 + [215])
    np.testing.assert_allclose(np.degrees(arm.velocity_limit), [150, 150, 180, 180, 180, 180])
    assert np.all(arm.effort_limit > 0)
    # stretched straight up: the flange is 800 mm above the shoulder; the side-mounted valve puts
    # the nozzle tip 80 mm further along the flange axis and 100 mm off it, pointing across it
    p, r = fk(arm, np.zeros(6))
    np.testing.assert_allclose(p[0], [-100.0, 30.0, 300.0 + 800.0 + 80.0], atol=1e-3)
    np.testing.assert_allclose(r[0], [[0, 0, -1], [0, 1, 0], [1, 0, 0]], atol=1e-6)
    assert arm.reach_mm >= np.linalg.norm(p[0] - arm.shoulder_mm)


def test_missing_tool_link_names_the_link_and_lists_the_links(world):
    with pytest.raises(RobotModelError, match=r"no link named 'flange'.*base_link \(base\), "
                                              r"link1, .*nozzle, tcp"):
        load_arm(world, DEFAULT_URDF, "flange")
    with pytest.raises(RobotModelError, match="no such URDF file"):
        load_arm(world, "no/such/arm.urdf")


def _tiny_urdf(tmp_path, n_joints=6, velocity="1.0"):
    """A chain of n revolute joints (z axes, 0.1 m links) written inline."""
    links = "".join(f'<link name="l{i}"><inertial><mass value="1"/><inertia ixx="0.01" ixy="0" '
                    f'ixz="0" iyy="0.01" iyz="0" izz="0.01"/></inertial></link>'
                    for i in range(n_joints + 1))
    joints = "".join(f'<joint name="j{i}" type="revolute"><parent link="l{i}"/>'
                     f'<child link="l{i + 1}"/><origin xyz="0 0 0.1"/><axis xyz="0 {i % 2} '
                     f'{1 - i % 2}"/><limit lower="-1" upper="1" effort="10" '
                     f'velocity="{velocity if i == 2 else 1.0}"/></joint>'
                     for i in range(n_joints))
    path = tmp_path / "tiny.urdf"
    path.write_text(f'<robot name="tiny">{links}{joints}</robot>')
    return path


def test_bad_models_fail_before_anything_runs(world, tmp_path):
    with pytest.raises(RobotModelError, match="joint 'j2' has a velocity limit of 0"):
        load_arm(world, _tiny_urdf(tmp_path, velocity="0"), "l6")
    with pytest.raises(RobotModelError, match="has 4 joints; a 6-D nozzle pose needs at least 6"):
        load_arm(world, _tiny_urdf(tmp_path, n_joints=4), "l4")


# -- nozzle orientation --------------------------------------------------------------------------
unit = st.tuples(*[st.floats(-1, 1)] * 3).map(np.array).filter(lambda v: np.linalg.norm(v) > 0.2)


@settings(max_examples=60, deadline=None)
@given(normal=unit, tangent=unit, tilt=st.floats(-60, 60), lead=st.floats(-60, 60))
def test_tool_frame_tilt_and_lead_follow_the_knot_frame(normal, tangent, tilt, lead):
    n = normal / np.linalg.norm(normal)
    t = tangent - (tangent @ n) * n
    assume(np.linalg.norm(t) > 0.2)
    t /= np.linalg.norm(t)
    r = tool_rotations(n[None], tangent[None], [0.0], tilt_deg=tilt, lead_deg=lead)[0]
    np.testing.assert_allclose(r.T @ r, np.eye(3), atol=1e-9)
    assert np.linalg.det(r) == pytest.approx(1.0)
    z, inward = r[:, 2], np.cross(n, t)
    tr, ld = np.radians(tilt), np.radians(lead)
    assert z @ inward == pytest.approx(np.sin(tr), abs=1e-9)
    assert z @ t == pytest.approx(np.sin(ld) * np.cos(tr), abs=1e-9)
    assert -z @ n == pytest.approx(np.cos(tr) * np.cos(ld), abs=1e-9)


def test_tool_rotations_interpolate_between_knots_and_wrap():
    pts, tan, nrm = rim_loop(n=8)
    knots = tool_rotations(nrm, tan, np.arange(8.0), tilt_deg=20)
    np.testing.assert_allclose(knots[:, :, 2] @ [0, 0, 1], -np.cos(np.radians(20)), atol=1e-12)
    # at phase 8 (the closed loop's end) the frame is knot 0's; halfway, halfway in angle
    np.testing.assert_allclose(tool_rotations(nrm, tan, [8.0], tilt_deg=20)[0], knots[0],
                               atol=1e-12)
    mid = tool_rotations(nrm, tan, [7.5], tilt_deg=20)[0]
    ang = [np.degrees(np.arccos(np.clip((np.trace(mid.T @ k) - 1) / 2, -1, 1)))
           for k in (knots[7], knots[0])]
    assert ang[0] == pytest.approx(ang[1], abs=1e-6) and ang[0] > 1
    with pytest.raises(InputError, match=r"phase must be finite and in \[0, 8\]"):
        tool_rotations(nrm, tan, [8.5])
    with pytest.raises(InputError, match="tangent 3 is zero or parallel"):
        tool_rotations(nrm, np.where(np.arange(8)[:, None] == 3, nrm, tan), [0.0])


# -- IK --------------------------------------------------------------------------------------------
def test_ik_along_the_rim_meets_residuals_and_limits(station):
    _, arm, jt = station
    assert len(jt.t_s) > 7000  # 1 kHz over the ~720 mm loop
    assert jt.position_residual_mm.max() <= 0.05
    assert jt.orientation_residual_deg.max() <= 0.1
    assert np.all(jt.q_rad >= arm.lower_rad) and np.all(jt.q_rad <= arm.upper_rad)
    assert jt.velocity_ratio <= 1.0 and jt.slowdown == 1.0 and not jt.slowed
    # the independent model agrees that the joints put the nozzle where it was asked
    p, r = fk_yourdfpy(arm, jt.q_rad[::250])
    assert np.linalg.norm(p - jt.tcp_mm[::250], axis=1).max() <= 0.05
    np.testing.assert_allclose(r[:, :, 2], np.tile([0, 0, -1.0], (len(r), 1)), atol=1e-4)


def test_station_reaches_a_larger_sole_tilted_with_margin(station):
    _, arm, _ = station
    pts, tan, nrm = rim_loop(a=175.0, b=82.5, n=120)  # 60 mm larger than the paper's sole
    phase = np.arange(0.0, 120.0, 0.25)
    rot = tool_rotations(nrm, tan, phase, tilt_deg=20, lead_deg=10)
    pos = np.column_stack([np.interp(phase, np.arange(121), np.append(pts[:, k], pts[0, k]))
                           for k in range(3)]) + [0.0, 0.0, 10.0]
    p_w, r_w = LAYOUT.sole_to_world(pos, rot)
    jt = solve_ik(arm, p_w, r_w, t_s=phase * 0.05)
    assert jt.position_residual_mm.max() <= 0.05 and jt.orientation_residual_deg.max() <= 0.1
    assert np.linalg.norm(p_w - arm.shoulder_mm, axis=1).max() < 0.75 * arm.reach_mm


def test_too_fast_trajectory_is_slowed_by_the_factor_needed(station):
    _, arm, jt = station
    fast = dict(t_s=jt.t_s / 10)
    only = solve_ik(arm, jt.tcp_mm, jt.tcp_rot, slow_down=False, **fast)
    assert only.slowdown > 1.05 and not only.slowed
    assert only.velocity_ratio == pytest.approx(only.slowdown)
    slowed = solve_ik(arm, jt.tcp_mm, jt.tcp_rot, **fast)
    assert slowed.slowed and slowed.slowdown == pytest.approx(only.slowdown / 0.99, rel=1e-9)
    assert slowed.velocity_ratio <= 1.0
    assert slowed.duration == pytest.approx(fast["t_s"][-1] * slowed.slowdown, abs=1e-3)
    assert slowed.position_residual_mm.max() <= 0.05
    with pytest.raises(ReachError, match=r"sample \d+: joint 'joint\d' would turn at .* "
                                         r"singularity or the IK changed branch") as exc:
        solve_ik(arm, jt.tcp_mm, jt.tcp_rot, max_slowdown=1.1, **fast)
    assert exc.value.reason == "joint velocity"


def test_unreachable_knot_fails_before_ik_with_its_index(station):
    _, arm, _ = station
    knots = LAYOUT.sole_to_world(rim_loop(n=43)[0])
    knots[17] = [2500.0, 0.0, 25.0]
    with pytest.raises(ReachError, match=r"knot 17 at \(2500.0, 0.0, 25.0\) mm is out of reach")\
            as exc:
        check_reach(arm, knots)
    assert exc.value.index == 17 and exc.value.reason == "out of reach"


def test_ik_stops_at_the_sample_that_leaves_the_workspace(station):
    _, arm, jt = station
    p = jt.tcp_mm[:600].copy()
    p[300:] = np.linspace(p[299], [800.0, 450.0, 25.0], 300)  # across the belt, away from the arm
    with pytest.raises(ReachError, match=r"sample \d+ at .*out of reach: no IK solution") as exc:
        solve_ik(arm, p, jt.tcp_rot[:600])
    assert 300 < exc.value.index < 600 and exc.value.reason == "out of reach"
    assert np.linalg.norm(p[exc.value.index] - p[299]) > 100


def test_ik_names_a_joint_held_at_its_limit(station):
    _, arm, jt = station
    tight = dataclasses.replace(arm, lower_rad=np.r_[-0.05, arm.lower_rad[1:]],
                                upper_rad=np.r_[0.05, arm.upper_rad[1:]])
    with pytest.raises(ReachError, match=r"joint limit: 'joint1' is held at its (lower|upper) "
                                         r"limit") as exc:
        solve_ik(tight, jt.tcp_mm[::20], jt.tcp_rot[::20], q0=np.r_[0.0, jt.q_rad[0, 1:]])
    assert exc.value.reason == "joint limit"


def test_bad_ik_input_is_rejected(station):
    _, arm, jt = station
    with pytest.raises(InputError, match=r"rotations of shape \(10, 3, 3\)"):
        solve_ik(arm, jt.tcp_mm[:10], jt.tcp_rot[:9])
    with pytest.raises(InputError, match="sample 5 does not"):
        solve_ik(arm, jt.tcp_mm[:10], jt.tcp_rot[:10], t_s=np.r_[np.arange(5.0), np.arange(5.0)])
    with pytest.raises(InputError, match="unknown IK method 'ccd'"):
        solve_ik(arm, jt.tcp_mm[:10], jt.tcp_rot[:10], method="ccd")


def test_pybullet_ik_meets_the_same_residuals(station):
    _, arm, jt = station
    pb_jt = solve_ik(arm, jt.tcp_mm[:1500], jt.tcp_rot[:1500], method="pybullet")
    assert pb_jt.position_residual_mm.max() <= 0.05
    assert pb_jt.orientation_residual_deg.max() <= 0.1
    np.testing.assert_allclose(pb_jt.q_rad, jt.q_rad[:1500], atol=1e-4)  # same branch


def test_joint_csv_has_one_column_per_joint_and_no_clobber(station, tmp_path):
    _, _, jt = station
    path = jt.to_csv(tmp_path / "joints.csv")
    cols = read_csv(path, ["t_s"] + [f"q{k}_rad" for k in range(1, 7)])
    np.testing.assert_allclose(cols["q6_rad"], jt.q_rad[:, 5], atol=1e-9)
    with pytest.raises(OutputExistsError):
        jt.to_csv(path)


# -- execution ---------------------------------------------------------------------------------------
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
    assert log.error_max_mm < 0.3 and log.error_mean_mm < 0.15
    assert log.orientation_error_deg.max() < 0.1
    cruise = log.speed_mm_s[(log.t_s > 0.5) & (log.t_s < log.t_s[-1] - 0.5)]
    assert abs(cruise.mean() - 100.0) < 0.5 and cruise.max() < 102.0
    assert log.speed_mm_s[-1] < 5.0  # ends at rest


def test_feedforward_off_lags_by_speed_over_loop_gain(station):
    w, arm, jt = station
    log = execute(w, arm, jt, feedforward=False, velocity_gain=1.0, position_gain_1_s=100.0)
    cruise = log.error_mm[(log.t_s > 1.0) & (log.t_s < log.t_s[-1] - 1.0)]
    assert cruise.mean() == pytest.approx(100.0 / 100.0, rel=0.1)  # v / Kv = 1 mm


def test_kuka_iiwa_swaps_in(world):
    arm = load_station(world, LAYOUT, KUKA, "lbr_iiwa_link_7")
    assert arm.dof == 7
    t, pos, _ = sample_loop(rim_loop()[0])
    p_w, r_w = LAYOUT.sole_to_world(pos + [0.0, 0.0, 20.0], nozzle_down(len(pos)))
    jt = solve_ik(arm, p_w, r_w, t_s=t)
    assert jt.position_residual_mm.max() <= 0.05 and jt.orientation_residual_deg.max() <= 0.1
    assert np.all(jt.q_rad >= arm.lower_rad) and np.all(jt.q_rad <= arm.upper_rad)
    log = execute(world, arm, jt)
    assert log.error_max_mm < 0.5


# -- CLI -------------------------------------------------------------------------------------------
def _write_inputs(tmp_path, n_knots=43):
    pts, tan, nrm = rim_loop(n=n_knots)
    t, pos, _ = sample_loop(pts, speed=200.0, accel=2000.0)
    traj = tmp_path / "traj.csv"
    np.savetxt(traj, np.column_stack([t, pos]), delimiter=",", header="t_s,x_mm,y_mm,z_mm",
               comments="")
    knots = tmp_path / "knots.csv"
    np.savetxt(knots, np.column_stack([pts, tan, nrm]), delimiter=",",
               header="x_mm,y_mm,z_mm,tx,ty,tz,nx,ny,nz", comments="")
    return traj, knots, t


def test_cli_robot_writes_joints_and_prints_tracking(tmp_path, capsys):
    traj, knots, t = _write_inputs(tmp_path)
    out = tmp_path / "joints.csv"
    args = ["robot", str(traj), "-o", str(out), "--knots", str(knots), "--tilt", "10",
            "--standoff", "3"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "tracking error: mean" in text and "x real time" in text
    cols = read_csv(out, ["t_s", "q1_rad", "q6_rad"])
    np.testing.assert_allclose(cols["t_s"], t, atol=1e-9)
    assert main(args) == 2  # no overwrite without --force
    assert "exists already" in capsys.readouterr().err


def test_cli_robot_rejects_bad_requests(tmp_path, capsys):
    traj, _, _ = _write_inputs(tmp_path)
    out = str(tmp_path / "j.csv")
    assert main(["robot", str(traj), "-o", out, "--tilt", "5"]) == 2
    assert "--tilt and --lead need --knots" in capsys.readouterr().err
    assert main(["robot", str(traj), "-o", out, "--urdf", KUKA]) == 2
    assert "--urdf needs --tool-link" in capsys.readouterr().err
    assert main(["robot", str(traj), "-o", out, "--urdf", KUKA, "--tool-link", "tcp"]) == 2
    assert "no link named 'tcp'" in capsys.readouterr().err
    assert not os.path.exists(out)
