"""The robot profile: validation, per-arm defaults, settings.json round trip, CLI options."""

from __future__ import annotations

import json

import pytest
from robot_cases import KUKA

from cell.cellrun import RunSettings
from cell.cli import build_parser
from cell.cli.run import settings_from_args
from cell.collisions import CollisionCheck
from cell.errors import InputError
from cell.profile import DEFAULT_JOINT_ACCELERATION_RAD_S2, RobotProfile
from cell.station import CellLayout


def test_defaults_are_the_built_in_arm_and_its_servo_model():
    p = RobotProfile()
    assert p.urdf is None and p.tool_link == "tcp" and p.home_rad is None
    assert (p.position_gain_1_s, p.velocity_gain) == (100.0, 0.6)
    assert p.acceleration_limits_rad_s2(6) == (DEFAULT_JOINT_ACCELERATION_RAD_S2,) * 6 == (10.0,) * 6
    own = RobotProfile(urdf=KUKA, tool_link="lbr_iiwa_link_7",
                       joint_acceleration_limit_rad_s2=[15, 7.5, 10, 12.5, 15, 20, 20])
    assert own.acceleration_limits_rad_s2(7) == (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
    with pytest.raises(InputError, match="has 7 values; the arm has 6 joints"):
        own.acceleration_limits_rad_s2(6)


def test_the_urdf_is_read_before_any_stage_tool_link_and_joint_counts(tmp_path):
    from cell.profile import urdf_chain

    assert urdf_chain(None, "tcp") == tuple(f"joint{k}" for k in range(6))  # the Indy7's
    assert len(urdf_chain(KUKA, "lbr_iiwa_link_7")) == 7
    assert urdf_chain(KUKA, "lbr_iiwa_link_3") == ("lbr_iiwa_joint_1", "lbr_iiwa_joint_2",
                                                    "lbr_iiwa_joint_3")
    with pytest.raises(InputError, match=r"robot.home_rad has 2 values; the arm has 6 joints "
                                         r"from its base to 'tcp' \(joint0, "):
        RobotProfile(home_rad=(0.1, 0.2))
    with pytest.raises(InputError, match=r"robot.joint_acceleration_limit_rad_s2 has 6 values; "
                                         r"the arm has 7 joints"):
        RobotProfile(urdf=KUKA, tool_link="lbr_iiwa_link_7", joint_acceleration_limit_rad_s2=[5] * 6)
    with pytest.raises(InputError, match=r"robot.tool_link 'nosuch': no such link in indy7.urdf; "
                                         r"its links are: link0, link1"):
        RobotProfile(tool_link="nosuch")
    junk = tmp_path / "junk.urdf"
    junk.write_text("solid not a urdf\n")
    with pytest.raises(InputError, match="not a URDF"):
        RobotProfile(urdf=str(junk))


def test_run_refuses_a_wrong_home_before_the_first_stage(tmp_path, capsys):
    from cell.cli import main

    assert main(["run", "--out", str(tmp_path / "r"), "--home", "1", "2"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("solecell run: error: ") and "robot.home_rad has 2 values" in err
    assert "stage" not in err and list(tmp_path.iterdir()) == []  # refused before any stage
    assert main(["run", "--out", str(tmp_path / "r"), "--max-tilt", "95"]) == 2
    assert capsys.readouterr().err.startswith("solecell run: error: --max-tilt: joints.max_tilt_deg")


@pytest.mark.parametrize("change, message", [
    (dict(urdf="no/such.urdf"), "robot.urdf no/such.urdf: no such file"),
    (dict(tool_link=""), "robot.tool_link must be a link name"),
    (dict(tcp_offset_mm=(0, 0)), r"Expected robot.tcp_offset_mm of shape \(3,\)"),
    (dict(tcp_offset_mm=(0, 0, 5000)), "over 2 m: in mm"),
    (dict(tcp_rpy_deg=(0, float("nan"), 0)), r"robot.tcp_rpy_deg\[1\] is not finite"),
    (dict(home_rad=()), "robot.home_rad needs at least 1 rows"),
    (dict(joint_acceleration_limit_rad_s2=(1, 0)), "must all be > 0"),
    (dict(position_gain_1_s=2000), r"robot.position_gain_1_s must be in \(0, 1000\]|<= 1000"),
    (dict(velocity_gain=1.5), r"robot.velocity_gain must be in \[0, 1\]"),
])
def test_bad_profiles_are_refused(change, message):
    with pytest.raises(InputError, match=message):
        RobotProfile(**change)


def test_a_profile_layout_and_check_round_trip_through_settings_json(tmp_path):
    s = RunSettings(robot=RobotProfile(urdf=KUKA, tool_link="lbr_iiwa_link_7",
                                       tcp_offset_mm=(0, 0, 150), tcp_rpy_deg=(0, 0, 30),
                                       home_rad=(0.1, 0.2, 0.3, -1.2, 0.0, 1.1, 0.0),
                                       position_gain_1_s=80, velocity_gain=1.0,
                                       joint_acceleration_limit_rad_s2=(10,) * 7),
                    layout=CellLayout(base_position_mm=(800.0, -600.0, 0.0)),
                    collisions=CollisionCheck(warn_clearance_mm=8.0))
    path = tmp_path / "settings.json"
    path.write_text(json.dumps({"settings": s.to_dict()}))
    back = RunSettings.from_json(path)
    assert back == s and back.robot.home_rad == (0.1, 0.2, 0.3, -1.2, 0.0, 1.1, 0.0)
    with pytest.raises(InputError, match=r"settings.collisions: unknown setting\(s\) margin"):
        RunSettings.from_dict({**s.to_dict(), "collisions": {"margin": 1}})


def test_cli_options_set_the_profile_the_base_and_the_check(tmp_path):
    args = build_parser().parse_args([
        "run", "--urdf", KUKA, "--tool-link", "lbr_iiwa_link_7", "--tcp-offset", "0", "0", "150",
        "--tcp-rpy", "0", "0", "30", "--home", "0.1", "0.2", "0.3", "-1.2", "0", "1.1", "0",
        "--position-gain", "80", "--velocity-gain", "1", "--joint-accel", "15", "7.5", "10",
        "12.5", "15", "20", "20", "--base-position", "800", "-600", "0",
        "--base-quat", "0", "0", "0.7071068", "0.7071068", "--no-collisions",
        "--clearance-warn", "8"])
    s = settings_from_args(args)
    r = s.robot
    assert (r.urdf, r.tool_link, r.tcp_offset_mm, r.tcp_rpy_deg) == (
        KUKA, "lbr_iiwa_link_7", (0.0, 0.0, 150.0), (0.0, 0.0, 30.0))
    assert r.home_rad == (0.1, 0.2, 0.3, -1.2, 0.0, 1.1, 0.0) and r.velocity_gain == 1.0
    assert r.joint_acceleration_limit_rad_s2 == (15.0, 7.5, 10.0, 12.5, 15.0, 20.0, 20.0)
    assert s.layout.base_position_mm == (800.0, -600.0, 0.0)
    assert s.collisions == CollisionCheck(enabled=False, warn_clearance_mm=8.0)
    assert settings_from_args(build_parser().parse_args(["run"])).robot == RobotProfile()


@pytest.mark.parametrize("argv, message", [
    (["--velocity-gain", "2"], "argument --velocity-gain: must be in [0, 1], got 2"),
    (["--tcp-offset", "0", "0"], "argument --tcp-offset: expected 3 arguments"),
    (["--base-quat", "0", "0", "0", "2"], "base_orientation_xyzw must be a unit quaternion"),
])
def test_bad_cli_values_exit_2_with_one_line(capsys, tmp_path, argv, message):
    from cell.cli import main

    out = tmp_path / "never"
    try:
        status = main(["run", *argv, "--out", str(out), "--no-progress"])
    except SystemExit as exc:  # argparse's own checks
        status = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 2 and len(err) == 1 and message in err[0], err
    assert not out.exists()


def test_the_readme_examples_are_the_tested_profiles():
    # the README's command line per arm sets what tests/test_arms.py runs
    import re
    import shlex
    from pathlib import Path

    import pybullet_data
    from robot_cases import arm_profiles

    text = (Path(__file__).parents[1] / "README.md").read_text()
    block = text.split("<!-- robot examples -->", 1)[1].split("```bash", 1)[1].split("```", 1)[0]
    commands = [" ".join(c.split()) for c in block.replace("\\\n", " ").splitlines()
                if c.startswith("solecell run")]
    seen = {}
    for line in commands:
        argv = shlex.split(line.split("#")[0].replace("$PB", pybullet_data.getDataPath()))[1:]
        s = settings_from_args(build_parser().parse_args(argv))
        seen[re.search(r"--out runs/(\w+)", line).group(1)] = (s.robot, s.layout)
    profiles = arm_profiles()
    assert seen == {"indy7": profiles["indy7"], "kuka": profiles["kuka_iiwa"],
                    "xarm6": profiles["xarm6"], "panda": profiles["panda"]}
