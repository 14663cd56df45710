"""The §4.2 comparison pinned, and the studies on a reduced setting (one size, one seed, a coarse
scan): folders and findings."""

import runpy
from pathlib import Path

import numpy as np
import pytest

from cell.cellrun import RunSettings
from cell.conveyor import SolePose
from cell.errors import InputError, OutputExistsError
from cell.geometry import distance_to_loop, hausdorff
from cell.knots import resample_knots
from cell.rim import extract_rim
from cell.scanner import ScannerConfig, scan
from cell.sole import SoleSpec, make_sole
from cell.studies import (
    DEFAULT_SEEDS,
    DEFAULT_SIZES,
    METHODS,
    compare_knot_counts,
    study_beta,
    study_knot_counts,
    study_limits,
    study_points,
)

QUICK = RunSettings(scanner=ScannerConfig(spacing_mm=0.5, rate_hz=250.0))


# ---- the paper's §4.2 comparison, pinned ----------------------------------------------------------
@pytest.fixture(scope="module")
def scanned_42():
    sole = make_sole(SoleSpec(size_eu=42, side="right"))
    sc = scan(sole, pose=SolePose(0.0, 0.0, 0.0), rng=np.random.default_rng(0))
    return sole, extract_rim(sc.points_sole)


def test_knot_count_comparison_pinned(scanned_42):
    sole, rim = scanned_42
    knots = [resample_knots(rim, n).positions for n in (169, 85, 43)]
    paper = compare_knot_counts(knots)  # beta 1, the paper's loop
    assert paper.counts == (169, 85, 43) and paper.max_distance_mm[0] == 0.0
    # this project: 0.13 mm (85 vs 169) and 0.36 mm (43 vs 169); the paper: < 1 and ~2 mm
    assert paper.max_distance_mm[1] == pytest.approx(0.130, abs=0.03)
    assert paper.max_distance_mm[2] == pytest.approx(0.364, abs=0.06)
    assert paper.max_distance_mm[2] > 2 * paper.max_distance_mm[1]
    # the one metric: the symmetric Hausdorff distance between the planned paths
    assert paper.max_distance_mm[2] == hausdorff(paper.paths[2], paper.paths[0])
    assert paper.max_distance_mm[2] >= distance_to_loop(paper.paths[2], paper.paths[0]).max()
    periodic = compare_knot_counts(knots, closed="periodic")
    assert periodic.max_distance_mm[2] == pytest.approx(0.246, abs=0.05)  # no seam corner
    assert paper.rows()[2] == {"n_knots": 43, "reference": 169, "closed": "paper", "beta": 1.0,
                               "max_distance_mm": paper.max_distance_mm[2]}
    for path in paper.paths:  # every path follows the true rim within half a millimetre
        assert hausdorff(path, sole.rim) < 0.5
    # a translated copy of the knots (the cell plans in the world frame) changes nothing
    moved = compare_knot_counts([k + [800.0, -20.0, 5.0] for k in knots])
    np.testing.assert_allclose(moved.max_distance_mm, paper.max_distance_mm, atol=1e-9)


def test_knot_count_comparison_rejects_bad_sets():
    square = np.array([[0, 0, 0], [10, 0, 0], [10, 10, 0], [0, 10, 0]], float)
    with pytest.raises(InputError, match="at least two knot sets, got 1"):
        compare_knot_counts([square])
    with pytest.raises(InputError, match=r"knot_sets\[1\] needs at least 4 rows"):
        compare_knot_counts([square, square[:3]])
    with pytest.raises(InputError, match="closed must be one of"):
        compare_knot_counts([square, square], closed="yes")


def test_knot_count_study_writes_its_folder(tmp_path, capsys):
    """Through the pipeline script: a thin caller of :func:`study_knot_counts`."""
    script = Path(__file__).resolve().parents[1] / "pipelines" / "study_knot_counts.py"
    knot_counts_main = runpy.run_path(str(script))["main"]
    out = tmp_path / "kc"
    assert knot_counts_main(["-o", str(out), "--size", "38", "--yaw", "10"]) == 0
    text = capsys.readouterr().out
    assert "43 knots (paper   ): max" in text and "from the 169-knot path" in text
    for name in ("knot_counts.csv", "knot_counts.md", "knot_counts.png"):
        assert (out / name).is_file()
    rows = (out / "knot_counts.csv").read_text().splitlines()
    assert rows[0] == "n_knots,reference,closed,beta,max_distance_mm" and len(rows) == 7
    assert [r.split(",")[2] for r in rows[1:]] == ["paper"] * 3 + ["periodic"] * 3
    d43 = float(rows[3].split(",")[4])
    assert 0.1 < d43 < 2.0 and rows[1].endswith(",0")
    with pytest.raises(OutputExistsError):
        study_knot_counts(out)
    assert knot_counts_main(["-o", str(out)]) == 2  # one line, status 2
    assert "exists already" in capsys.readouterr().err


def test_studies_refuse_bad_settings_before_writing_anything(tmp_path):
    out = tmp_path / "never"
    for call, match in [
        (lambda: study_points(out, sizes=(60,), seeds=(0,), base=QUICK), "size must be in"),
        (lambda: study_points(out, method="mine", base=QUICK), "method must be one of"),
        (lambda: study_beta(out, spacings=("even",), base=QUICK), "spacing must be one of"),
        (lambda: study_beta(out, glues=("sticky",), base=QUICK), "glue preset must be one of"),
        (lambda: study_beta(out, betas=(2.0,), base=QUICK), "beta must be in"),
        (lambda: study_limits(out, seeds=(-1,), base=QUICK), "seed must be an integer"),
        (lambda: study_points(out, counts=(169, 3), base=QUICK), "knot count must be an integer"),
    ]:
        with pytest.raises(InputError, match=match):
            call()
        assert not out.exists() and list(tmp_path.iterdir()) == []
    # a cycle's bad setting (here its knot count) is found before the first cycle runs
    with pytest.raises(InputError, match="n_knots must be"):
        study_points(out, counts=(169, 20_000), sizes=(42,), seeds=(0,), base=QUICK)
    assert list(tmp_path.iterdir()) == []


def test_the_methods_are_the_papers_and_this_projects():
    assert METHODS["paper"] == {"timing": "uniform-scale", "closed": "paper",
                                "knot_spacing": "subsample", "glue": {"flow_mode": "constant"}}
    own = RunSettings()
    assert METHODS["solecell"] == {"timing": own.timing, "closed": own.closed,
                                   "knot_spacing": own.knot_spacing,
                                   "glue": {"flow_mode": own.glue.flow_mode}}
    assert 42.0 in DEFAULT_SIZES and len(DEFAULT_SEEDS) >= 3
    assert SoleSpec(size_eu=42).length_mm == pytest.approx(290.0, abs=1.0)  # the paper's sole


@pytest.mark.slow
def test_points_study(tmp_path):
    res = study_points(tmp_path / "points", sizes=(42,), seeds=(0,), base=QUICK, progress=False)
    for name in ("summary.md", "summary.csv", "cycles.csv", "points.png", "fig20_paths.png",
                 "settings.json"):
        assert (res.out_dir / name).is_file()
    assert not any(p.name.startswith(".") for p in tmp_path.iterdir())
    for m in ("paper", "solecell"):
        assert res.entry(m, "n169")["path_max_diff_mm_mean"] == 0.0
        for e in (res.entry(m, v) for v in ("n85", "n43")):  # little difference in the glue
            assert e["coverage_mean"] > 0.98
    # the paper's loop and knots: 43 vs 169 about 2 mm (2.1-2.5), 85 vs 169 under 1 mm
    p85, p43 = (res.entry("paper", v)["path_max_diff_mm_mean"] for v in ("n85", "n43"))
    assert 1.8 < p43 < 3.0 and 0 < p85 < 1.0
    # this project's: evenly spaced knots on a C1 loop stay within half a millimetre
    s85, s43 = (res.entry("solecell", v)["path_max_diff_mm_mean"] for v in ("n85", "n43"))
    assert 0 < s85 <= s43 < 0.5
    text = (res.out_dir / "summary.md").read_text()
    assert "path_max_diff_mm (paper) | path_max_diff_mm (solecell)" in text


@pytest.mark.slow
def test_beta_study_ranks_chordal_first_away_from_the_seam(tmp_path):
    res = study_beta(tmp_path / "beta", sizes=(42,), seeds=(0,), base=QUICK, progress=False,
                     betas=(0.0, 1.0), spacings=("subsample",), glues=("ideal", "realistic"))
    assert {e["variant"] for e in res.summary} == {f"b{b:g}_subsample_{g}" for b in (0, 1)
                                                   for g in ("ideal", "realistic")}
    for name in ("beta.png", "fig23_speed_acc_jerk.png", "bead_width_beta.png", "summary.md"):
        assert (res.out_dir / name).is_file()
    for g in ("ideal", "realistic"):
        b0, b1 = (res.entry("paper", f"b{b}_subsample_{g}") for b in (0, 1))
        assert b1["speed_cv_mean"] < b0["speed_cv_mean"] / 3  # the paper: uniform speed at 1
        # away from the seam beta = 1 is several times more even: ranked first ...
        assert b1["width_range_mm_mean"] < b0["width_range_mm_mean"] / 3
        assert b1["width_std_mm_mean"] < b0["width_std_mm_mean"] / 3
        # ... though with the seam's blob counted it would not be (issue 13)
        assert b1["width_max_deviation_all_mm_mean"] > 0.8 * b0["width_max_deviation_all_mm_mean"]
        assert b1["seam_max_width_mm_mean"] > b1["width_p99_mm_mean"] + 1.0
        assert b1["jerk_max_mm_s3_mean"] > 0
    # the realistic dispenser's valve and blob act at the seam; constant flow is the same away
    ideal, real = (res.entry("paper", f"b1_subsample_{g}") for g in ("ideal", "realistic"))
    assert real["seam_max_width_mm_mean"] > ideal["seam_max_width_mm_mean"]
    assert real["width_mean_mm_mean"] == pytest.approx(ideal["width_mean_mm_mean"], rel=0.01)
    # this project's method: even everywhere at any beta
    ours = res.entry("solecell", "b1_subsample_ideal")
    assert ours["width_std_mm_mean"] < 0.15


@pytest.mark.slow
def test_limits_study(tmp_path):
    res = study_limits(tmp_path / "limits", sizes=(42,), seeds=(0,), betas=(1.0,), base=QUICK,
                       progress=False)
    assert {e["variant"] for e in res.summary} == {f"case{i}_b1" for i in (1, 2, 3)}
    for i, (vmax, amax) in enumerate([(1000, 2000), (1000, 3000), (300, 3000)], start=1):
        paper, ours = res.entry("paper", f"case{i}_b1"), res.entry("solecell", f"case{i}_b1")
        # the paper's law reaches its binding limit and respects the other
        ratio = max(paper["max_speed_mm_s_mean"] / vmax, paper["max_acceleration_mm_s2_mean"] / amax)
        assert ratio == pytest.approx(1.0, rel=1e-6)
        assert ours["cycle_time_s_mean"] < paper["cycle_time_s_mean"]  # time-optimal: faster
    # synchronised flow planned up to 490 mm/s (the joint limits re-time it, its peaks stay above
    # the pump's cap of 300 mm/s): the shortfall is counted (18.9 mm of path on this sole)
    assert res.entry("solecell", "case1_b1")["underdosed_length_mm_mean"] > 5.0
    assert res.entry("paper", "case1_b1")["underdosed_length_mm_mean"] == 0.0  # constant flow


def test_study_cli_refuses_options_of_another_study_with_one_line(tmp_path, capsys):
    from cell.cli import main

    out = tmp_path / "s"
    assert main(["study", "points", "--knots", "43", "-o", str(out)]) == 2
    assert main(["study", "limits", "--dispenser", "realistic", "-o", str(out)]) == 2
    assert main(["study", "points", "--betas", "0", "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 3 and "only for the beta study" in err[0] and "--betas" in err[2]
    assert not out.exists()
