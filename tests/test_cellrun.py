"""The whole cell end to end (real PyBullet in DIRECT mode), settings round trip, failures."""

import json

import numpy as np
import pytest

from cell import InputError, OutputExistsError, ReachError
from cell.cellrun import RunSettings, run_cell
from cell.cli import main
from cell.scanner import ScannerConfig
from cell.station import CellLayout

# a coarser scan than the default keeps the cycle short; everything else is the default cell
QUICK = RunSettings(scanner=ScannerConfig(spacing_mm=0.5, rate_hz=250.0))
RUN_FILES = ("settings.json", "sole.stl", "rim.csv", "glue_path.csv", "cloud.ply", "cloud.json",
             "knots.csv", "trajectory.csv", "joints.csv", "tracking.csv", "bead.json",
             "summary.json", "report.md", "sole_knots.png", "trajectory.png", "bead_top.png",
             "bead_profile.png")


def test_settings_round_trip(tmp_path):
    s = RunSettings(seed=7, n_knots=43, beta=0.5, timing="uniform-scale", closed="paper",
                    scanner=ScannerConfig(noise_mm=0.02), layout=CellLayout(station_x_mm=810.0))
    assert RunSettings.from_dict(json.loads(json.dumps(s.to_dict()))) == s
    (tmp_path / "s.json").write_text(json.dumps({"settings": s.to_dict()}))
    assert RunSettings.from_json(tmp_path / "s.json") == s


@pytest.mark.parametrize("patch, message", [
    ({"n_knot": 3}, "unknown setting.*n_knot"),
    ({"scanner": {"noise": 1}}, r"settings.scanner: unknown setting\(s\) noise"),
    ({"n_knots": 2}, r"n_knots must be an integer in \[4, 10000\]"),
    ({"closed": "yes"}, "closed must be one of 'periodic', 'paper'; got 'yes'"),
    ({"seed": -1}, "seed must be an integer >= 0"),
])
def test_bad_settings(patch, message):
    with pytest.raises(InputError, match=message):
        RunSettings.from_dict({**RunSettings().to_dict(), **patch})


@pytest.fixture(scope="module")
def cycle(tmp_path_factory):
    """One default cycle (coarse scan), shared by the tests that read its folder."""
    out = tmp_path_factory.mktemp("cell") / "run"
    return run_cell(QUICK, out)


@pytest.mark.slow
def test_cycle_writes_a_complete_run_folder(cycle):
    out = cycle.out_dir
    for name in RUN_FILES:
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    bead = json.loads((out / "bead.json").read_text())
    for key in ("coverage", "gaps_count", "longest_gap_mm", "glue_missed_fraction"):
        assert key in bead
    for key in ("width_mm", "offset_mm"):
        assert set(bead[key]) >= {"mean", "std", "min", "max"}
    # the width away from the seam is the headline; the seam has its own figures
    assert set(bead["width_mm"]) >= {"p1", "p99", "range", "max_deviation"}
    assert set(bead["seam"]) >= {"s_mm", "excess_volume_mm3", "max_width_mm", "extent_mm"}
    assert bead["pump_saturation"]["underdosed_length_mm"] == 0.0  # 100 mm/s, cap 300 mm/s
    report = (out / "report.md").read_text()
    for png in ("sole_knots.png", "trajectory.png", "bead_top.png", "bead_profile.png"):
        assert f"({png})" in report
    h = cycle.summary
    assert h["knots"] == 85
    assert h["knot_error_max_mm"] < 1.0  # scanned knots vs the true glue path
    assert h["coverage"] > 0.98 and h["gaps_count"] == 0
    assert h["tracking_error_max_mm"] < 0.5
    assert 2.0 < h["width_mean_mm"] < 6.0 and h["width_std_mm"] < 0.5
    assert h["glue_missed_fraction"] < 0.01
    assert abs(h["cycle_time_s"] - h["path_length_mm"] / 100.0) < 0.5  # cruising at 100 mm/s
    assert h["jerk_max_mm_s3"] == pytest.approx(cycle.trajectory.max_jerk()) and h["jerk_max_mm_s3"] > 0
    assert h["acceleration_step_max_mm_s2"] > 0  # the C1 path's acceleration steps at knots
    assert h["width_mean_mm"] == bead["width_mm"]["mean"] and h["seam_extent_mm"] is not None
    # the away-from-seam bins are a subset of all bins: their extremes lie within all bins' range
    every, away = bead["width_all_bins_mm"], bead["width_mm"]
    assert every["min"] <= away["min"] + 1e-12 and every["max"] >= away["max"] - 1e-12
    # the seam is knot 0, where the cycle starts, on the path near its start (the heel)
    assert min(bead["seam"]["s_mm"], bead["path_length_mm"] - bead["seam"]["s_mm"]) < 10.0
    assert "seam" in report
    knots = np.loadtxt(out / "knots.csv", delimiter=",", skiprows=1)
    assert knots.shape == (85, 9)
    # the stage results travel in memory, equal to what was written
    np.testing.assert_allclose(cycle.knots.positions, knots[:, :3], atol=1e-5)
    assert h["cycle_time_s"] == pytest.approx(cycle.joints.duration)  # executed, not planned
    assert h["planned_cycle_time_s"] == pytest.approx(cycle.trajectory.duration)
    assert cycle.bead.coverage == h["coverage"] and cycle.deposit.landed_count > 1000
    assert len(cycle.tracking.t_s) == cycle.stages["execute"]["steps"]
    files = json.loads((out / "summary.json").read_text())["files"]
    assert files["cloud"] == {"path": "cloud.ply", "frame": "belt"}
    assert files["trajectory"]["frame"] == "world" and files["sole_mesh"]["frame"] == "sole"
    assert "| `trajectory.csv` | world |" in report


@pytest.mark.slow
def test_config_round_trip_reproduces_the_run(cycle, tmp_path):
    again = tmp_path / "again"
    assert main(["run", "--config", str(cycle.out_dir / "settings.json"), "--out", str(again),
                 "--no-progress"]) == 0
    for name in ("knots.csv", "trajectory.csv", "joints.csv", "tracking.csv", "bead.json",
                 "rim.csv", "glue_path.csv", "cloud.ply", "settings.json"):
        assert (again / name).read_bytes() == (cycle.out_dir / name).read_bytes(), name


def test_run_never_overwrites(tmp_path, capsys):
    out = tmp_path / "taken"
    out.mkdir()
    (out / "mine.txt").write_text("keep")
    with pytest.raises(OutputExistsError):
        run_cell(QUICK, out)
    assert main(["run", "--out", str(out), "--no-progress"]) == 2
    assert "exists already" in capsys.readouterr().err
    assert (out / "mine.txt").read_text() == "keep" and len(list(out.iterdir())) == 1


@pytest.mark.slow
def test_a_failing_stage_keeps_its_error_and_leaves_nothing(tmp_path, capsys):
    # a station out of the arm's reach: the IK stage fails before anything is executed
    far = RunSettings.from_dict({**QUICK.to_dict(), "layout": {**QUICK.to_dict()["layout"],
                                                               "station_x_mm": 1700.0}})
    out = tmp_path / "far"
    with pytest.raises(ReachError, match="stage 'ik' failed: .*out of reach") as err:
        run_cell(far, out)
    assert err.value.stage == "ik" and err.value.reason == "out of reach"
    assert isinstance(err.value.index, int) and err.value.index >= 0
    assert list(tmp_path.iterdir()) == []  # no folder under the final name, no hidden temp
    (tmp_path / "far.json").write_text(json.dumps({"settings": far.to_dict()}))
    assert main(["run", "--config", str(tmp_path / "far.json"), "--out", str(out),
                 "--no-progress"]) == 2
    err_lines = capsys.readouterr().err.strip().splitlines()
    assert len(err_lines) == 1 and "stage 'ik' failed" in err_lines[0]
    assert not out.exists()


def test_stage_errors_keep_type_and_attributes():
    from cell.cellrun import _Stages
    from cell.errors import RimError

    stage = _Stages(progress=False)
    with pytest.raises(RimError) as err, stage("knots"):
        raise RimError("the rim has a gap", gap_at=(12.5, 3.0))
    assert err.value.gap_at == (12.5, 3.0) and err.value.stage == "knots"
    assert str(err.value) == "stage 'knots' failed: the rim has a gap"
    with pytest.raises(OutputExistsError) as err2, stage("report"):
        raise OutputExistsError("/tmp/x")
    assert err2.value.path == "/tmp/x" and "exists already" in str(err2.value)


@pytest.mark.slow
def test_cli_run_with_options_prints_a_summary(tmp_path, capsys):
    out = tmp_path / "cli"
    assert main(["run", "--out", str(out), "--size", "38", "--side", "right", "--n", "43",
                 "--beta", "0.5", "--timing", "time-optimal", "--speed", "80", "--v-max", "150",
                 "--flow-mode", "constant", "--knot-spacing", "subsample", "--dispenser",
                 "realistic", "--no-progress"]) == 0
    text = capsys.readouterr().out
    assert "coverage" in text and "report:" in text and "jerk_max_mm_s3" in text
    s = RunSettings.from_json(out / "settings.json")
    assert (s.sole.size_eu, s.sole.side, s.n_knots, s.beta, s.timing, s.glue.flow_mode) == \
        (38.0, "right", 43, 0.5, "time-optimal", "constant")
    assert s.knot_spacing == "subsample" and s.glue.preset == "realistic"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["stages"]["glue"]["blob_volume_mm3"] == pytest.approx(0.5 * 150 * 0.040)
    assert summary["stages"]["glue"]["preset"] == "realistic"
    assert "dispenser physics realistic" in (out / "report.md").read_text()
    tr = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    assert np.linalg.norm(tr[:, 4:7], axis=1).max() <= 150 * (1 + 1e-9)


def test_cli_options_come_from_the_settings(capsys):
    from cell.cli import build_parser
    from cell.cli.run import options, settings_from_args

    parser = build_parser()
    assert settings_from_args(parser.parse_args(["run"])) == RunSettings()  # no option: defaults
    args = parser.parse_args(["run", "--speed", "80", "--flow-mode", "constant", "--random-sole"])
    s = settings_from_args(args)
    assert (s.speed_mm_s, s.glue.flow_mode, s.random_sole) == (80.0, "constant", True)
    real = settings_from_args(parser.parse_args(["run", "--dispenser", "realistic",
                                                 "--knot-spacing", "subsample"]))
    assert real.glue.preset == "realistic" and real.glue.flow_mode == RunSettings().glue.flow_mode
    assert real.knot_spacing == "subsample"
    with pytest.raises(SystemExit):
        parser.parse_args(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    d = RunSettings()
    for flag in options():
        assert flag in text, flag
    assert f"(default: {d.speed_mm_s:g})" in text and f"(default: {d.n_knots})" in text
    with pytest.raises(InputError, match=r"^--speed: speed_mm_s must be in \[5, 500\], got 600"):
        settings_from_args(parser.parse_args(["run", "--speed", "600"]))
