"""``solecell robot``: trajectory CSV -> joint trajectory within the joint limits -> execution ->
joints.csv (or a ROS 2 bag), and its refusals."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from robot_cases import KUKA, rim_loop, sample_loop

from cell.cli import main
from cell.io import read_csv

JOINTS = [f"joint{k}" for k in range(6)]  # the Indy7's names


def _write_inputs(tmp_path, n_knots=43, speed=200.0, accel=2000.0):
    pts, tan, nrm = rim_loop(n=n_knots)
    t, pos, _ = sample_loop(pts, speed=speed, accel=accel)
    traj = tmp_path / "traj.csv"
    np.savetxt(traj, np.column_stack([t, pos]), delimiter=",", header="t_s,x_mm,y_mm,z_mm",
               comments="")
    knots = tmp_path / "knots.csv"
    np.savetxt(knots, np.column_stack([pts, tan, nrm]), delimiter=",",
               header="x_mm,y_mm,z_mm,tx,ty,tz,nx,ny,nz", comments="")
    return traj, knots, t


def _write_plan(tmp_path, n_knots=43, speed=50.0):
    """A planned trajectory (``solecell plan``'s CSV, with velocities) through a rim's knots."""
    import cell

    pts, tan, nrm = rim_loop(n=n_knots)
    plan = cell.plan(pts, v_max=speed, a_max=1000.0, timing="constant-speed", closed="periodic")
    traj = plan.to_csv(tmp_path / "plan.csv")
    knots = tmp_path / "knots.csv"
    np.savetxt(knots, np.column_stack([pts, tan, nrm]), delimiter=",",
               header="x_mm,y_mm,z_mm,tx,ty,tz,nx,ny,nz", comments="")
    return traj, knots, plan.times(1000.0)


def _held(cols, limit_acc=10.0):
    """Peak |velocity| / limit and |acceleration| / limit over the CSV's joints."""
    vel = np.array([2.617993878] * 3 + [3.141592654] * 3)  # the Indy7: 150 and 180 deg/s
    v = max(np.abs(cols[f"{n}_rad_s"]).max() / vel[k] for k, n in enumerate(JOINTS))
    a = max(np.abs(cols[f"{n}_rad_s2"]).max() / limit_acc for n in JOINTS)
    return v, a


def test_cli_robot_writes_joints_and_prints_tracking(tmp_path, capsys):
    traj, knots, t = _write_plan(tmp_path)
    out = tmp_path / "joints.csv"
    args = ["robot", str(traj), "-o", str(out), "--knots", str(knots), "--tilt", "10",
            "--standoff", "3"]
    assert main(args) == 0
    text = capsys.readouterr().out
    assert "tracking error: mean" in text and "x real time" in text
    assert "in the sole frame" in text and "re-timed" not in text
    cols = read_csv(out, ["t_s", "flow_mm3_s"] + [f"{n}_rad{u}" for n in JOINTS
                                                 for u in ("", "_s", "_s2")])
    np.testing.assert_allclose(cols["t_s"], t, atol=1e-9)  # within the limits: timing kept
    assert max(_held(cols)) <= 1.0
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["robot"] == "solecell_indy7" and side["tool_link"] == "tcp"
    assert side["frame"] == "world" and side["input_frame"] == "sole"
    assert side["base_position_mm"] == [620.0, -450.0, 0.0] and side["joint_names"] == JOINTS
    assert main(args) == 2  # no overwrite without --force
    assert "exists already" in capsys.readouterr().err


def test_cli_robot_retimes_a_trajectory_the_joints_cannot_follow(tmp_path, capsys):
    # a 43-knot polygon at 200 mm/s: its corners ask 30x the joints' acceleration limits
    traj, knots, t = _write_inputs(tmp_path)
    out = tmp_path / "joints.csv"
    assert main(["robot", str(traj), "-o", str(out), "--knots", str(knots)]) == 0
    text = capsys.readouterr().out
    assert "re-timed within the joint limits" in text and "acceleration limit" in text
    cols = read_csv(out)
    v, a = _held(cols)
    assert v <= 1.0 and a <= 1.0 + 1e-6 and a > 0.95  # every limit held, the binding one used
    assert cols["t_s"][-1] > 1.1 * t[-1]  # 1.17x longer on the Indy7
    assert f"-> {cols['t_s'][-1]:.3f} s" in text  # the new cycle time is reported
    speed = np.linalg.norm(np.diff(np.column_stack([cols[f"{n}_rad"] for n in JOINTS]), axis=0),
                           axis=1)
    assert np.all(np.isfinite(speed))
    # ... or it stops, naming the joint and the sample, and writes nothing
    stop = tmp_path / "stop.csv"
    assert main(["robot", str(traj), "-o", str(stop), "--knots", str(knots),
                 "--joint-limits", "stop"]) == 2
    err = [line for line in capsys.readouterr().err.splitlines()
           if line.strip() and not line.startswith("IK:")]  # the progress bar aside
    assert len(err) == 1 and "joint 'joint" in err[0] and "at sample " in err[0]
    assert "% of its limit" in err[0] and not stop.exists()


def test_cli_robot_retimes_a_jump_within_every_limit(tmp_path, capsys):
    # a 200 mm jump in the middle of a trajectory (the issue: "slowed 9.2x", still 203 % of the
    # velocity limit, written anyway): now every joint limit is held and the cycle time given
    traj, _, t = _write_inputs(tmp_path, speed=100.0, accel=1000.0)
    cols = read_csv(traj)
    z = cols["z_mm"] + np.where(np.arange(len(t)) >= 3000, 200.0, 0.0)
    np.savetxt(traj, np.column_stack([t, cols["x_mm"], cols["y_mm"], z]), delimiter=",",
               header="t_s,x_mm,y_mm,z_mm", comments="")
    out = tmp_path / "joints.csv"
    assert main(["robot", str(traj), "-o", str(out)]) == 0
    text = capsys.readouterr().out
    got = read_csv(out)
    v, a = _held(got)
    assert v <= 1.0 and a <= 1.0 + 1e-6
    assert "re-timed within the joint limits" in text and f"-> {got['t_s'][-1]:.3f} s" in text
    assert got["t_s"][-1] > t[-1]


def test_cli_robot_writes_a_ros2_bag(tmp_path, capsys):
    pytest.importorskip("rosbags")
    from rosbags.rosbag2 import Reader

    traj, knots, t = _write_plan(tmp_path)
    bag = tmp_path / "bag"
    assert main(["robot", str(traj), "-o", str(bag), "--knots", str(knots), "--format",
                 "ros2bag"]) == 0
    assert "(ROS 2 bag)" in capsys.readouterr().out
    with Reader(bag) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
    assert counts == {"/joint_trajectory": 1, "/tcp_path": 1, "/solecell/controller": 1,
                      "/glue/flow_mm3_s": len(t)}
    assert main(["robot", str(traj), "-o", str(bag), "--format", "ros2bag"]) == 2
    assert "exists already" in capsys.readouterr().err


def test_cli_robot_rejects_bad_requests(tmp_path, capsys):
    traj, _, _ = _write_inputs(tmp_path)
    out = str(tmp_path / "j.csv")
    assert main(["robot", str(traj), "-o", out, "--tilt", "5"]) == 2
    assert "--tilt and --lead need --knots" in capsys.readouterr().err
    assert main(["robot", str(traj), "-o", out, "--urdf", KUKA]) == 2
    assert "--urdf needs --tool-link" in capsys.readouterr().err
    assert main(["robot", str(traj), "-o", out, "--urdf", KUKA, "--tool-link", "tcp"]) == 2
    assert "robot.tool_link 'tcp': no such link in model.urdf" in capsys.readouterr().err
    assert not os.path.exists(out)
