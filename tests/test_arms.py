"""Any real arm in the cell: the built-in Indy7 and pybullet_data's KUKA iiwa, xArm6 and Panda run
the default cycle within the targets, or say why not; a copy of a URDF gives the same run; a
collision stops the run naming link, body and sample (end-to-end, slow)."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest
from robot_cases import arm_profiles

from cell.arm import DEFAULT_URDF
from cell.cellrun import RunSettings, run_cell, simulate
from cell.cli import main
from cell.collisions import CollisionCheck
from cell.errors import CollisionError
from cell.profile import RobotProfile
from cell.scanner import ScannerConfig
from cell.world import World

QUICK = RunSettings(scanner=ScannerConfig(spacing_mm=0.5, rate_hz=250.0))


def test_warnings_name_retiming_clearance_speed_torque_and_pump_saturation():
    from types import SimpleNamespace as NS

    from cell.cellrun import _cycle_warnings as _warnings
    from cell.collisions import Clearance
    from cell.execute import TorqueDemand, TrackingLog

    t = np.arange(1, 1001) * 1e-3
    cmd = np.column_stack([100.0 * t, np.zeros((1000, 2))])
    vel = np.column_stack([np.where((t > 0.4) & (t < 0.45), 130.0, 100.0),  # 30 % fast a while
                           np.zeros((1000, 2))])
    rot = np.broadcast_to(np.eye(3), (1000, 3, 3))
    log = TrackingLog(t, cmd, rot, vel, cmd, rot, 1.0)
    jt = NS(slowed=True, slowdown=1.25, duration=1.25, joint_names=("j1", "j2"))
    clear = Clearance({"sole": 2.0, "self": None}, {"sole": "link5", "self": None},
                      {"sole": 812, "self": None}, np.arange(3), 5.0)
    deposit = NS(underdosed_length_mm=12.5, missing_volume_mm3=0.75, emitted_volume_mm3=74.25)
    hot = TorqueDemand(np.array([0.4, 2.5]), np.array([3, 40]), np.array([10.0, 50.0]),
                       np.array([5.0, 900.0]))
    lines = _warnings(QUICK, 1.0, None, jt, clear, log, deposit, hot)
    assert [x.split(":")[0] for x in lines] == ["re-timed", "clearance", "TCP speed",
                                                "motor torque", "pump saturated"]
    assert "slowed the plan by 1.250x" in lines[0]
    assert lines[1] == "clearance: link link5 passes 2.0 mm from the sole at sample 812 (under 5 mm)"
    assert "off the plan by up to 30 %" in lines[2] and "torque limits" in lines[2]
    assert "'j2' 50 N m (2.5x its limit, sample 40)" in lines[3]
    assert "over 12.5 mm of the path: 0.8 mm³ of glue short (1.0 %)" in lines[4]
    shaky = TrackingLog(t, cmd, rot, np.column_stack([100.0 + 30.0 * (np.arange(1000) // 40 % 2),
                                                      np.zeros((1000, 2))]), cmd, rot, 1.0)
    none = NS(underdosed_length_mm=0.0)
    (line,) = [x for x in _warnings(QUICK, 1.0, None, jt, None, shaky, none, hot)
               if x.startswith("TCP speed")]
    assert "servo chatter: try other servo gains" in line  # off the plan half the time
    calm = TorqueDemand(np.array([0.4, 0.5]), np.zeros(2, int), np.zeros(2), np.zeros(2))
    quiet = _warnings(QUICK, 1.0, None, NS(slowed=False, joint_names=("j1", "j2")), None,
                      TrackingLog(t, cmd, rot, np.gradient(cmd, t, axis=0), cmd, rot, 1.0),
                      none, calm)
    assert quiet == []  # nothing to say: nothing said


@pytest.mark.slow
@pytest.mark.parametrize("name", list(arm_profiles()))
def test_each_arm_runs_the_default_cycle_or_names_the_cause(name, tmp_path):
    profile, layout = arm_profiles()[name]
    res = run_cell(RunSettings(robot=profile, layout=layout), tmp_path / name, figures=False,
                   replay=False)
    h = res.summary
    assert h["coverage"] >= 0.95 and h["glue_missed_fraction"] < 0.01
    if h["cycle_time_s"] != pytest.approx(h["planned_cycle_time_s"]):  # re-timed: and says so
        assert any(w.startswith("re-timed:") for w in res.warnings)
    assert res.stages["ik"]["start"]["margin"] > 0.15  # the search kept off the joint limits
    # measured (benchmarks/bench_arms.py): tracking max 0.043 / 0.043 / 0.002 / 0.042 mm, TCP speed
    # off the plan 0.8 / 0.9 / 1.0 / 0.9 %; before the nozzle's orientation was C2 along the path,
    # the xarm6's and the panda's motors could not follow its corners at the knots
    assert h["tracking_error_max_mm"] <= 0.5 and h["tcp_speed_error_max"] <= 0.02
    # the xarm6: re-timed 1.001x; the xarm6's and the panda's placeholder inertias replaced
    assert all(w.startswith("re-timed:") or "placeholder" in w for w in res.warnings)
    # every warning is in the report, summary.json and bead.json
    report = (res.out_dir / "report.md").read_text()
    for doc in ("summary.json", "bead.json"):
        assert json.loads((res.out_dir / doc).read_text())["warnings"] == list(res.warnings)
    assert all(f"**Warning:** {w}" in report for w in res.warnings)


@pytest.mark.slow
def test_a_copy_of_the_built_in_urdf_gives_the_same_cycle(tmp_path):
    copy = tmp_path / "mine" / "robot.urdf"
    copy.parent.mkdir()
    shutil.copy(DEFAULT_URDF, copy)
    runs = []
    for urdf in (None, str(copy)):
        with World() as w:
            runs.append(simulate(dataclasses.replace(QUICK, robot=RobotProfile(urdf=urdf)), w))
    a, b = runs
    assert np.array_equal(a.joints.q_rad, b.joints.q_rad)
    assert np.array_equal(a.tracking.tcp_mm, b.tracking.tcp_mm)
    assert a.summary == b.summary


@pytest.mark.slow
def test_a_collision_stops_the_run_naming_link_body_and_sample(tmp_path, capsys):
    # the nozzle tilted 30 deg toward the inside of the loop: the valve leans out over the rim
    # and the wrist housing goes down into the belt beside the sole (42 mm deep at the start)
    bad = dataclasses.replace(QUICK, tilt_deg=30.0)
    out = tmp_path / "crash"
    with pytest.raises(CollisionError) as exc:
        run_cell(bad, out)
    err = exc.value
    assert (err.stage, err.body, err.link) == ("ik", "belt", "link5")
    assert err.distance_mm < -10 and err.index >= 0 and not out.exists()
    assert list(tmp_path.iterdir()) == []  # nothing left, not even the temporary folder
    cfg = tmp_path / "crash.json"
    cfg.write_text(json.dumps({"settings": bad.to_dict()}))
    assert main(["run", "--config", str(cfg), "--out", str(out), "--no-progress"]) == 2
    (line,) = capsys.readouterr().err.strip().splitlines()
    assert f"stage 'ik' failed: sample {err.index}: link link5 collides with the belt" in line
    # not checking lets it run (and the wrist through the belt): the user's call
    unchecked = dataclasses.replace(bad, collisions=CollisionCheck(enabled=False))
    with World() as w:
        assert "collisions" not in simulate(unchecked, w).stages


@pytest.mark.slow
def test_the_check_sees_the_wrist_over_the_heel_with_the_short_valve(tmp_path):
    # the valve the Indy7 carried before (tip 100 mm off the flange axis, not 150): at the toe,
    # where the nozzle tilts with the toe spring, its wrist housing passes over the sole's heel
    # edge 300 mm behind the tip (urdf/README.md): the default scan passes it 2.3 mm above, a
    # clearance warning
    text = DEFAULT_URDF.read_text()
    short = (text.replace('<origin xyz="0.0000 0.0000 0.1100" rpy="0 0 0"/>',
                          '<origin xyz="0.0000 0.0000 0.0600" rpy="0 0 0"/>')
             .replace('<origin xyz="0.0000 0.0000 0.0350" rpy="0 0 0"/>\n      <geometry><cylinder '
                      'radius="0.0250" length="0.1500"/>',
                      '<origin xyz="0.0000 0.0000 0.0100" rpy="0 0 0"/>\n      <geometry><cylinder '
                      'radius="0.0250" length="0.1000"/>'))
    assert short != text
    urdf = tmp_path / "indy7_short_valve.urdf"
    urdf.write_text(short)
    with World() as w:
        res = simulate(dataclasses.replace(RunSettings(), robot=RobotProfile(urdf=str(urdf))), w)
    (line,) = [x for x in res.warnings if x.startswith("clearance:")]
    assert "link link5 passes" in line and "from the sole" in line


@pytest.mark.slow
def test_a_nozzle_following_a_steep_toe_drives_the_wrist_into_the_belt():
    # a random sole whose toe's knots lean 29 deg: a nozzle that follows them (no tilt cap) puts
    # the Indy7's wrist into the belt, and the check stops the run naming link, body and sample;
    # with the default cap (20 deg from vertical) it glues (12 of 12 dataset samples of seed 5,
    # against 6 of 12 uncapped)
    from cell.datasample import sample_settings
    from cell.dataset import sample_seed

    s = sample_settings(sample_seed(5, 1))
    steep = dataclasses.replace(s, joints=dataclasses.replace(s.joints, max_tilt_deg=90.0))
    with World() as w, pytest.raises(CollisionError,
                                     match=r"sample \d+: link link5 collides with the belt"):
        simulate(steep, w)
    with World() as w:
        res = simulate(s, w)
    assert res.summary["coverage"] > 0.95 and "collisions" in res.stages


@pytest.mark.slow
def test_the_xarm6_wrist_chatters_under_soft_servos(tmp_path):
    # its light wrist needs velocity gain 1 (its profile): with 0.3 the TCP shakes along
    profile, layout = arm_profiles()["xarm6"]
    soft = dataclasses.replace(QUICK, robot=dataclasses.replace(profile, velocity_gain=0.3),
                               layout=layout)
    with World() as w:
        res = simulate(soft, w)
    (line,) = [x for x in res.warnings if x.startswith("TCP speed:")]
    assert "servo chatter: try other servo gains" in line
    assert res.summary["tcp_speed_error_max"] > 1.0  # the glue sees a TCP at twice its speed
