"""Joint motion of the whole cell (real PyBullet, DIRECT mode): smooth joints on the default
cycle, joint limits held (re-timed, or the run stops naming the joint and sample), the export,
and ``solecell robot`` reading a run's own files in their frames."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from cell.cellrun import RunSettings, run_cell
from cell.cli import main
from cell.errors import JointLimitError
from cell.io import read_csv
from cell.jointlimits import JointMotion
from cell.profile import RobotProfile
from cell.scanner import ScannerConfig

QUICK = RunSettings(scanner=ScannerConfig(spacing_mm=0.5, rate_hz=250.0))
pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def cycle(tmp_path_factory):
    return run_cell(QUICK, tmp_path_factory.mktemp("joints") / "run", figures=False, replay=False)


def _columns(cols, names, unit):
    return np.column_stack([cols[f"{n}{unit}"] for n in names])


def test_default_cycle_moves_the_joints_smoothly(cycle):
    jt = cycle.joints
    names = jt.joint_names
    cols = read_csv(cycle.out_dir / "joints.csv")
    q, qd, qdd = (_columns(cols, names, u) for u in ("_rad", "_rad_s", "_rad_s2"))
    t = cols["t_s"]
    assert np.abs(qdd).max(axis=0).max() <= 20.0  # every joint, the whole cycle
    assert np.abs(qd / jt.velocity_limit).max() <= 1.0
    assert np.abs(qdd / jt.acceleration_limit).max() <= 1.0 + 1e-9
    # no jump in joint velocity beyond what the accelerations explain (the law's u'' switches at
    # its own grid points, between samples: 25 % and a hundredth of the limit for that; the
    # knot-to-knot slerp this replaces reached 5-50 times the limit)
    dt = np.diff(t)[:, None]
    step = np.abs(np.diff(qd, axis=0))
    explained = 1.25 * np.maximum(np.abs(qdd[:-1]), np.abs(qdd[1:])) + 1e-2 * jt.acceleration_limit
    assert np.all(step <= explained * dt)
    # and the velocities are those of the positions a controller is sent (the trapezoid rule,
    # whose error is at most a quarter of the velocity's change over the period)
    trapezoid = np.abs(np.diff(q, axis=0) / dt - 0.5 * (qd[:-1] + qd[1:]))
    assert np.all(trapezoid <= 0.25 * explained * dt + 1e-6)
    assert jt.position_residual_mm.max() < 0.01 and jt.orientation_residual_deg.max() < 0.01
    assert cols["flow_mm3_s"].max() == pytest.approx(150.0, rel=0.02)  # 100 mm/s cruise
    # the figures reach summary.json and the report
    summary = json.loads((cycle.out_dir / "summary.json").read_text())
    joints = summary["stages"]["ik"]["joints"]
    assert set(joints["max_acceleration_rad_s2"]) == set(names)
    for name in names:
        assert joints["max_acceleration_rad_s2"][name] == pytest.approx(
            np.abs(cols[f"{name}_rad_s2"]).max(), rel=1e-6)
        assert joints["max_jerk_rad_s3"][name] > 0
    assert summary["headline"]["joint_acceleration_max_rad_s2"] <= 20.0
    assert summary["files"]["joints_info"] == {"path": "joints.json",
                                               "frame": "world (robot base pose)"}
    report = (cycle.out_dir / "report.md").read_text()
    assert "## Joints" in report and f"| {names[2]} |" in report
    info = json.loads((cycle.out_dir / "joints.json").read_text())
    assert info["robot"] == "solecell_indy7" and info["joint_names"] == list(names)


def test_low_acceleration_limits_retime_the_cycle(tmp_path):
    slow = dataclasses.replace(QUICK, robot=RobotProfile(joint_acceleration_limit_rad_s2=(2.0,) * 6))
    res = run_cell(slow, tmp_path / "run", figures=False, replay=False)
    assert res.joints.slowed and res.summary["cycle_time_s"] > res.summary["planned_cycle_time_s"]
    assert any(w.startswith("re-timed: the plan broke the joint limits") for w in res.warnings)
    cols = read_csv(tmp_path / "run" / "joints.csv")
    qdd = _columns(cols, res.joints.joint_names, "_rad_s2")
    assert np.abs(qdd).max() <= 2.0 * (1 + 1e-9) and np.abs(qdd).max() > 1.9
    report = (tmp_path / "run" / "report.md").read_text()
    assert "**Warning:** re-timed" in report
    traj = read_csv(tmp_path / "run" / "trajectory.csv")  # the re-timed plan is what is written
    assert traj["t_s"][-1] == pytest.approx(cols["t_s"][-1])
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["warnings"] == list(
        res.warnings)


def test_a_stop_names_the_joint_and_sample(tmp_path, capsys):
    stop = dataclasses.replace(QUICK, joints=JointMotion(on_limit="stop"),
                               robot=RobotProfile(joint_acceleration_limit_rad_s2=(2.0,) * 6))
    with pytest.raises(JointLimitError) as err:
        run_cell(stop, tmp_path / "run")
    e = err.value
    assert e.stage == "ik" and e.kind == "acceleration" and e.limit == 2.0 and e.value > 2.0
    assert e.joint.startswith("joint") and e.sample >= 0
    assert not (tmp_path / "run").exists()
    (tmp_path / "s.json").write_text(json.dumps({"settings": stop.to_dict()}))
    assert main(["run", "--config", str(tmp_path / "s.json"), "--out", str(tmp_path / "cli"),
                 "--no-progress"]) == 2
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert f"joint '{e.joint}'" in line and f"at sample {e.sample}" in line


def test_robot_reads_a_runs_trajectory_and_knots_in_their_frames(cycle, tmp_path, capsys):
    run = cycle.out_dir
    out = tmp_path / "joints.csv"
    assert main(["robot", str(run / "trajectory.csv"), "--knots", str(run / "knots.csv"),
                 "-o", str(out)]) == 0
    text = capsys.readouterr().out
    assert "TRAJ.csv in the world frame" in text and "re-timed" not in text
    assert "tracking error: mean" in text
    got, want = read_csv(out), read_csv(run / "joints.csv")
    np.testing.assert_allclose(got["t_s"], want["t_s"], atol=1e-9)
    names = cycle.joints.joint_names
    # the same joint motion as the cell's: same path, frames (belt -> world), stand-off, arm
    np.testing.assert_allclose(_columns(got, names, "_rad"), _columns(want, names, "_rad"),
                               atol=2e-3)
    assert json.loads(out.with_suffix(".json").read_text())["input_frame"] == "world"
    # a frame that contradicts the run's is refused, naming it
    assert main(["robot", str(run / "knots.csv"), "--frame", "sole", "-o",
                 str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err
    assert "missing column(s) t_s" in err  # knots are not a trajectory
    assert main(["robot", str(run / "trajectory.csv"), "--frame", "sole", "-o",
                 str(tmp_path / "y.csv")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "in the world frame (its run's summary.json), not 'sole'" in err[0]
    copy = tmp_path / "traj.csv"  # a copy outside the run: the frame must be said
    copy.write_bytes((run / "trajectory.csv").read_bytes())
    assert main(["robot", str(copy), "-o", str(tmp_path / "z.csv")]) == 2
    assert "out of reach" in capsys.readouterr().err  # read as the sole frame: 800 mm off
    assert main(["robot", str(copy), "--frame", "world", "-o", str(tmp_path / "z.csv")]) == 0
