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

pytestmark = pytest.mark.slow
QUICK = RunSettings(scanner=ScannerConfig(spacing_mm=0.5, rate_hz=250.0))


@pytest.mark.parametrize("name", list(arm_profiles()))
def test_each_arm_runs_the_default_cycle_or_names_the_cause(name, tmp_path):
    profile, layout = arm_profiles()[name]
    res = run_cell(RunSettings(robot=profile, layout=layout), tmp_path / name, figures=False,
                   replay=False)
    h = res.summary
    assert h["coverage"] >= 0.95 and h["glue_missed_fraction"] < 0.01
    assert h["cycle_time_s"] == pytest.approx(h["planned_cycle_time_s"])  # not re-timed
    assert res.stages["ik"]["start"]["margin"] > 0.15  # the search kept off the joint limits
    motors = [w for w in res.warnings if w.startswith("motor torque:")]
    if name in ("indy7", "kuka_iiwa"):  # measured: 0.04 / 0.05 mm, 0.8 % / 0.8 %
        assert h["tracking_error_max_mm"] <= 0.5 and h["tcp_speed_error_max"] <= 0.02
        assert res.warnings == ()
    else:
        # with the plan's tool rotation turning a corner at each knot (joint accelerations of
        # several 100 rad/s^2) these motors (xarm6: 50 N m on joint 1; panda: 12 N m on its
        # wrist) cannot follow at the corners: the run says so, naming the joints
        assert h["tracking_error_max_mm"] <= 0.5 and h["tcp_speed_error_max"] <= 0.02 or motors
    # every warning is in the report, summary.json and bead.json
    report = (res.out_dir / "report.md").read_text()
    for doc in ("summary.json", "bead.json"):
        assert json.loads((res.out_dir / doc).read_text())["warnings"] == list(res.warnings)
    assert all(f"**Warning:** {w}" in report for w in res.warnings)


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


def test_the_check_sees_the_wrist_over_the_heel_with_the_short_valve(tmp_path):
    # the valve the Indy7 carried before (tip 100 mm off the flange axis, not 150): at the toe,
    # where the nozzle tilts with the toe spring, its wrist housing dips into the sole's heel
    # edge 300 mm behind the tip (urdf/README.md)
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
    with World() as w, pytest.raises(CollisionError, match=r"link link5 collides with the sole"):
        simulate(dataclasses.replace(QUICK, robot=RobotProfile(urdf=str(urdf))), w)
    # a clearance check without the stop: the default scan passes it 2.5 mm above, a warning
    with World() as w:
        res = simulate(dataclasses.replace(RunSettings(), robot=RobotProfile(urdf=str(urdf))), w)
    (line,) = [x for x in res.warnings if x.startswith("clearance:")]
    assert "link link5 passes" in line and "from the sole" in line
