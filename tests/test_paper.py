"""Regression on the paper's tables, its statements about Table 3, and the paper-simulation
folder."""

import json
from pathlib import Path

import numpy as np
import pytest

from cell.baselines import CUBIC_END_CONDITIONS, chord_deviation, cubic_spline, overshoot_past_knots
from cell.errors import InputError
from cell.io import read_points_csv
from cell.planner import plan
from cell.studies import (
    PAPER_TABLE3_CLAIMS,
    PAPER_TASKS,
    paper_simulation,
    printed_eq10,
    table3,
    table3_verdicts,
)

DATA = Path(__file__).resolve().parents[1] / "data"
GOLDEN_KEYS = ("max_speed", "max_acceleration", "motion_time", "t_max_acceleration",
               "printed_eq10_max_acceleration", "printed_eq10_motion_time")


@pytest.mark.parametrize("task", ["task1", "task2"])
def test_table1_data_files_hold_the_papers_knots(task):
    np.testing.assert_array_equal(read_points_csv(DATA / f"paper_table1_{task}.csv"), PAPER_TASKS[task])


@pytest.mark.regression
def test_table3_golden_values():
    """Golden values: SoleCell's own Table 3 at both beta and its verdicts, pinned to catch
    unintended change (they mirror the implementation, not an independent reference). Regenerate
    after an intended change with ``.venv/bin/python tests/test_paper.py --regenerate``."""
    expected = json.loads((DATA / "paper_table3_expected.json").read_text())
    for row, exp in zip(table3(), expected["rows"], strict=True):
        for key in GOLDEN_KEYS:
            assert getattr(row, key) == pytest.approx(exp[key], rel=1e-9, abs=1e-9), \
                (row.beta, row.case, key)
    verdicts = table3_verdicts(table3())
    assert [{"0": v.holds[0.0], "1": v.holds[1.0]} for v in verdicts] == \
        [e["holds"] for e in expected["verdicts"]]


def test_table3_at_both_beta():
    got = table3()
    assert [(r.beta, r.case) for r in got] == [(b, c) for b in (0.0, 1.0) for c in (1, 2, 3)]
    assert [r.binding for r in got] == ["acceleration", "acceleration", "speed"] * 2
    # issue 13's figures: beta = 1 reproduces Table 3, beta = 0 does not
    by = {(r.beta, r.case): r for r in got}
    assert by[(1.0, 1)].max_speed == pytest.approx(282.8, abs=0.05)
    assert by[(1.0, 1)].motion_time - by[(1.0, 2)].motion_time == pytest.approx(0.713, abs=5e-4)
    assert by[(1.0, 3)].max_acceleration == pytest.approx(2250.5, abs=0.05)
    assert by[(0.0, 1)].max_speed == pytest.approx(519.0, abs=0.05)
    assert by[(0.0, 1)].motion_time - by[(0.0, 2)].motion_time == pytest.approx(0.530, abs=5e-4)
    # the peaks: beta = 1 at t = 0 (the paper), beta = 0 at the last knot
    tr = plan(PAPER_TASKS["task2"], beta=0.0, v_max=1000, a_max=2000)
    assert np.linalg.norm(tr.sample(tr.duration)[2]) == pytest.approx(2000.0, rel=1e-12)
    assert by[(0.0, 1)].t_max_acceleration == pytest.approx(tr.duration)
    tr1 = plan(PAPER_TASKS["task2"], beta=1.0, v_max=1000, a_max=2000)
    assert np.linalg.norm(tr1.sample(0.0)[2]) == pytest.approx(2000.0, rel=1e-12)


def test_each_statement_of_the_paper_holds_at_beta_1_and_three_fail_at_beta_0():
    verdicts = table3_verdicts(table3())
    assert [(v.case, v.statement) for v in verdicts] == [(c, s) for c, s, _ in PAPER_TABLE3_CLAIMS]
    expected = json.loads((DATA / "paper_table3_expected.json").read_text())["verdicts"]
    assert [{"0": v.holds[0.0], "1": v.holds[1.0]} for v in verdicts] == [e["holds"] for e in expected]
    assert all(v.holds[1.0] for v in verdicts)
    failing = [v.statement for v in verdicts if not v.holds[0.0]]
    assert failing == ["max speed below 300 mm/s",
                       "max acceleration 2000 mm/s² (= a_r,max) when time is zero",
                       "motion time decreased by approximately 0.7 s (from case 1)"]
    assert verdicts[3].values[1.0] == "0.713 s" and verdicts[3].values[0.0] == "0.530 s"


def test_printed_eq10_breaks_the_limit_when_it_speeds_up_and_is_over_cautious_when_it_slows():
    rows = printed_eq10(beta=0.0, a_limits=(250.0, 500.0, 2000.0, 3000.0))
    for e in rows:
        kc = e["k_corrected"]
        if kc < 1:  # the corrected scaling speeds the unscaled knot times up: printed breaks
            assert e["ratio"] > 1.0 and e["time_printed"] < e["time_corrected"]
        else:  # it slows them down: printed holds the limit, needlessly slowly
            assert e["ratio"] < 1.0 and e["time_printed"] > e["time_corrected"]
    # the printed acceleration is a_r,max^2 / a_planned when acceleration binds
    e = rows[0]
    assert e["max_acceleration"] == pytest.approx(250.0**2 / e["a_planned"], rel=1e-12)
    assert rows[2]["ratio"] == pytest.approx(3831.3 / 2000.0, rel=1e-4)  # Table 3 case 1
    with pytest.raises(InputError, match="beta must be in"):
        printed_eq10(beta=2.0)


@pytest.mark.parametrize("task", ["task1", "task2"])
def test_cubic_spline_bulges_most_between_knots_3_and_4_and_passes_no_knot(task):
    knots = PAPER_TASKS[task]
    tr = plan(knots, beta=1.0, v_max=1000, a_max=2000)
    cs = cubic_spline(knots, tr.knot_times)
    cr = chord_deviation(lambda t: tr.sample(t)[0], knots, tr.knot_times)
    dev = chord_deviation(cs, knots, tr.knot_times)
    assert np.argmax(dev) == 2  # segment between knots 3 and 4 (1-based)
    assert dev[2] > 1.5 * cr[2]
    # clamped: at rest at both ends, through every knot at the same knot times
    np.testing.assert_allclose(cs(tr.knot_times[[0, -1]], 1), 0.0, atol=1e-9)
    np.testing.assert_allclose(cs(tr.knot_times), knots, atol=1e-9)
    assert "clamped" in CUBIC_END_CONDITIONS
    # neither path runs past a knot along its chord on the paper's tasks
    assert overshoot_past_knots(cs, knots, tr.knot_times).max() == 0.0


def test_overshoot_past_a_knot_measures_a_path_that_goes_beyond_it():
    """x = 10 t + 6 sin(pi t) runs past the knot at x = 10 and comes back to it at t = 1: its
    farthest point is where 10 + 6 pi cos(pi t) = 0."""
    knots = np.array([(0.0, 0.0, 0.0), (10.0, 0.0, 0.0)])

    def path(t):
        return np.column_stack([10 * t + 6 * np.sin(np.pi * t), 0.5 * np.sin(np.pi * t), 0 * t])

    t_far = np.arccos(-10 / (6 * np.pi)) / np.pi
    beyond = 10 * t_far + 6 * np.sin(np.pi * t_far) - 10.0  # 1.87 mm
    got = overshoot_past_knots(path, knots, np.array([0.0, 1.0]), samples=20001)[0]
    assert got == pytest.approx(beyond, abs=1e-6)
    # the chord deviation is a distance to the segment, so it counts that too
    assert chord_deviation(path, knots, np.array([0.0, 1.0]))[0] >= got


def test_paper_simulation_writes_its_folder_whole(tmp_path):
    out = tmp_path / "paper"
    res = paper_simulation(out, repeats=2)
    names = {p.name for p in out.iterdir()}
    for name in ("summary.md", "settings.json", "table3.json", "table3_cases.png", "task1_beta.png",
                 "task2_beta.png", "task2_cubic.png", "table1_task2_knots.csv",
                 "task2_beta0_trajectory.csv"):
        assert name in names
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())  # no staging left
    text = (out / "summary.md").read_text()
    assert "Table 2" in text and "20.7" in text and "6 of 6 at beta = 1" in text
    assert "3 of 6 at beta = 0" in text and "speeds a" in text and "clamped" in text
    assert "0.000, 0.485, 1.456, 2.913, 3.884 s" in text  # task 2's knot times, stated
    assert "matches neither" not in text and "acceleration ratio alone" not in text
    doc = json.loads((out / "table3.json").read_text())
    assert len(doc["rows"]) == 6 and len(doc["verdicts"]) == len(PAPER_TABLE3_CLAIMS)
    assert res.durations["task1"][0.0] == pytest.approx(res.durations["task1"][1.0], rel=1e-12)
    with pytest.raises(FileExistsError, match="exists already"):
        paper_simulation(out, repeats=1)
    # bad settings are refused before anything is written
    with pytest.raises(InputError, match="repeats must be an integer"):
        paper_simulation(tmp_path / "never", repeats=0)
    assert not (tmp_path / "never").exists()
    paper_simulation(out, repeats=1, force=True)  # replaced whole
    assert (out / "summary.md").is_file()


if __name__ == "__main__":  # python tests/test_paper.py --regenerate: re-pin the golden values
    import dataclasses
    import sys

    if sys.argv[1:] == ["--regenerate"]:
        path = DATA / "paper_table3_expected.json"
        doc = json.loads(path.read_text())
        rows = table3()
        doc["rows"] = [dataclasses.asdict(r) for r in rows]
        doc["verdicts"] = [{"case": v.case, "statement": v.statement,
                            "holds": {"0": v.holds[0.0], "1": v.holds[1.0]}}
                           for v in table3_verdicts(rows)]
        path.write_text(json.dumps(doc, indent=2) + "\n")
        print(f"wrote {path}")
