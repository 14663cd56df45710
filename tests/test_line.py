"""The line: soles on one belt, the scanner through the belt's stops, parts per hour."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cell.cellrun import RunSettings
from cell.conveyor import Conveyor, ConveyorConfig
from cell.errors import InputError, LimitError
from cell.line import LineSettings, _encoder_gated, _tracking_start, run_line


def test_line_settings_are_checked(tmp_path):
    with pytest.raises(LimitError, match="parts"):
        LineSettings(parts=0)
    with pytest.raises(InputError, match="mode"):
        LineSettings(mode="fast")
    with pytest.raises(InputError, match="no such folder"):
        LineSettings(meshes=str(tmp_path / "none"))
    with pytest.raises(InputError, match="stops"):
        LineSettings(cell=RunSettings(conveyor=ConveyorConfig(stops=((1.0, 1.0),))))


def test_the_cli_refuses_bad_input_with_one_line(tmp_path, capsys):
    from cell.cli import main

    assert main(["line", "--parts", "0", "--out", str(tmp_path / "x")]) == 2
    assert "parts" in capsys.readouterr().err and not (tmp_path / "x").exists()


@pytest.mark.slow
def test_a_scan_through_a_belt_stop_is_stitched_by_the_encoder(world, rng):
    from cell.scanner import scan_body
    from cell.sole import SoleSpec, make_sole

    sole = make_sole(SoleSpec(size_eu=38))
    clouds = []
    for stops in ((), ((1.2, 1.5),)):
        with __import__("cell.world").world.World() as w:
            belt = Conveyor(w, ConveyorConfig(stops=stops))
            body = belt.place(sole)
            scan = scan_body(belt, body, rng=np.random.default_rng(0))
            clouds.append((scan, _encoder_gated(scan)))
    (plain, plain_g), (stopped, gated) = clouds
    assert len(stopped.profile_encoder_mm) > len(plain.profile_encoder_mm) + 600  # 1.5 s at 500 Hz
    assert plain_g is plain  # nothing to gate on a running belt
    # one profile per line of travel again, and the same sole
    assert abs(len(np.unique(gated.profile)) - len(plain.profile_encoder_mm)) < 0.03 * len(
        plain.profile_encoder_mm)
    a, b = plain.points_belt[plain.on_sole], gated.points_belt[gated.on_sole]
    np.testing.assert_allclose(a.min(0), b.min(0), atol=0.5)
    np.testing.assert_allclose(a.max(0), b.max(0), atol=0.5)


@pytest.fixture(scope="module")
def lines(tmp_path_factory):
    """Two-part lines (seed 3: a cupped sole among them) in each mode, run on first use; the
    default five parts are benchmarks/bench_line.py's."""
    base, out = tmp_path_factory.mktemp("line"), {}

    def get(mode):  # run on first use: under pytest-xdist a worker runs only what its tests read
        if mode not in out:
            out[mode] = run_line(LineSettings(parts=2, mode=mode, plan_s=1.5, workers=2, seed=3),
                                 base / mode)
        return out[mode]

    return get


@pytest.mark.slow
def test_stop_and_go_stops_the_belt_for_every_part(lines):
    res = lines("stop-and-go")
    s = res.summary
    assert s["belt_stops"] == 2 and s["parts"] == 2
    t0, t1 = res.times
    # the belt stands while the arm glues: each stop covers its part's glue
    for t in res.times:
        start, dwell = t.stop
        assert start < t.glue[0] and t.glue[1] == pytest.approx(start + 0.1 + dwell)
    assert t1.glue[0] >= t0.glue[1] + res.settings.transit_s - 1e-9
    assert t1.plan[1] == pytest.approx(t1.scan[1] + 1.5)
    assert s["parts_per_hour"] == pytest.approx(3600.0 / (t1.glue[1] - t0.glue[1]))
    assert s["coverage_min"] >= 0.95
    doc = json.loads((res.out_dir / "line.json").read_text())
    assert doc["summary"]["parts_per_hour"] == pytest.approx(s["parts_per_hour"])
    assert len(doc["parts"]) == 2 and (res.out_dir / "timeline.png").stat().st_size > 10_000
    for k in range(2):
        part = res.out_dir / "parts" / f"part-{k:02d}"
        assert (part / "bead.json").is_file() and (part / "replay.html").is_file()


@pytest.mark.slow
def test_tracking_never_stops_the_belt_and_is_faster(lines):
    track, stop = lines("tracking").summary, lines("stop-and-go").summary
    assert track["belt_stops"] == 0 and track["coverage_min"] >= 0.95
    assert track["offset_abs_mean_mm"] <= 0.3
    assert track["parts_per_hour"] > stop["parts_per_hour"]
    # the arm kept up on the moving belt without re-timing (a tracked cycle cannot wait), the
    # cupped sole's too (part 1, EU 36), its nozzle's tilt limited (the report says so)
    parts = lines("tracking").parts
    assert all(p["slowdown"] == 1.0 for p in parts)
    assert [bool(p["warnings"]) for p in parts] == [False, True]
    assert "tilt across the path was limited" in parts[1]["warnings"][0]
    assert track["robot_utilisation"] > stop["robot_utilisation"]
    # a tracked part's replay carries the belt's motion (the sole rides on); a stopped one not
    html = {m: (lines(m).out_dir / "parts" / "part-01" / "replay.html").read_text()
            for m in ("stop-and-go", "tracking")}
    assert '"belt_motion":{' in html["tracking"] and '"belt_motion":null' in html["stop-and-go"]


def test_a_tracked_part_starts_centred_on_time_late_in_the_window_or_refuses():
    from cell.cellrun import stage_plan
    from cell.tracking import TrackingSettings, path_span_mm, sweep

    run = RunSettings(mode="tracking", tracking=TrackingSettings(window_mm=(400.0, 1200.0)))
    u = np.linspace(0.0, 2 * np.pi, 40, endpoint=False)  # counter-clockwise from the heel
    traj = stage_plan(run, np.column_stack([800 - 80 * np.cos(u), -40 * np.sin(u),
                                            np.full_like(u, 20.0)]))
    belt, enc_st = run.conveyor, 1000.0  # the sole is centred at the station at encoder 1000
    t, x, window = sweep(run, traj, enc_st)
    a, b = path_span_mm(x, t, belt.speed_mm_s)
    # on time: the sweep centred on the station, no wait
    start, e, wait = _tracking_start(run, traj, enc_st, belt, 1.0, 1.0, 1.0)
    assert e + 0.5 * (a + b) == pytest.approx(800.0) and start == pytest.approx(e / 100.0)
    assert wait == (start, start)
    # the arm is late: the part starts when it is free, further downstream
    late = start + 0.3
    start2, e2, wait2 = _tracking_start(run, traj, enc_st, belt, 1.0, late, 1.0)
    assert start2 == pytest.approx(late) and e2 == pytest.approx(100.0 * late)
    assert wait2 == (start, late) and e2 + b <= 1200.0
    # too late: the sole would be out of the window before the arm could start on it
    t_hi = (1200.0 - b) / 100.0
    with pytest.raises(LimitError, match="widen the gap") as exc:
        _tracking_start(run, traj, enc_st, belt, 1.0, t_hi + 0.5, 1.0)
    assert exc.value.name == "gap_mm" and exc.value.value == pytest.approx(50.0)


@pytest.mark.slow
def test_a_belt_too_fast_for_the_window_stops_the_line_and_leaves_nothing(tmp_path):
    s = LineSettings(parts=2, mode="tracking", plan_s=1.0, workers=1,
                     cell=RunSettings(conveyor=ConveyorConfig(speed_mm_s=400.0)))
    with pytest.raises(LimitError, match="largest feasible belt speed") as exc:
        run_line(s, tmp_path / "line")
    assert exc.value.part == 0 and str(exc.value).startswith("part 0: ")
    assert not list(tmp_path.iterdir())  # neither the line folder nor its hidden sibling
