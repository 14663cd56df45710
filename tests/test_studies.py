"""The studies on a reduced setting (one size, one seed, a coarse scan): folders and findings."""

import numpy as np
import pytest

from cell.cellrun import RunSettings
from cell.scanner import ScannerConfig
from cell.studies import study_beta, study_limits, study_points

QUICK = RunSettings(scanner=ScannerConfig(spacing_mm=0.5, rate_hz=250.0))


def by_variant(res):
    return {e["variant"]: e for e in res.summary}


@pytest.mark.slow
def test_points_study(tmp_path):
    res = study_points(tmp_path / "points", sizes=(42,), seeds=(0,), base=QUICK, progress=False)
    for name in ("summary.md", "summary.csv", "cycles.csv", "points.png", "settings.json"):
        assert (res.out_dir / name).is_file()
    v = by_variant(res)
    assert v["n169"]["path_max_diff_mm_mean"] == 0.0
    # fewer knots, farther from the 169-knot path; all within the paper's ~2 mm
    assert 0 < v["n85"]["path_max_diff_mm_mean"] <= v["n43"]["path_max_diff_mm_mean"] < 2.0
    for e in res.summary:  # little difference in the glue (§4.2)
        assert e["coverage_mean"] > 0.98
        assert abs(e["width_mean_mm_mean"] - v["n169"]["width_mean_mm_mean"]) < 0.2


@pytest.mark.slow
def test_beta_study_shows_chordal_is_most_uniform(tmp_path):
    res = study_beta(tmp_path / "beta", sizes=(42,), seeds=(0,), base=QUICK, progress=False,
                     laws=(("uniform-scale", "constant"), ("constant-speed", "speed-synchronised")))
    v = by_variant(res)
    cv = [v[f"paper_b{b:g}"]["speed_cv_mean"] for b in (0.0, 0.5, 1.0)]
    assert cv[2] < cv[0]  # the paper: uniform speed with beta = 1
    wd = [v[f"paper_b{b:g}"]["width_std_mm_mean"] for b in (0.0, 0.5, 1.0)]
    assert wd[2] < wd[0]  # and an even bead
    ours = v["constant-sync_b1"]
    assert ours["speed_cv_mean"] < cv[2] and ours["width_std_mm_mean"] <= wd[2]
    assert (res.out_dir / "beta.png").is_file()


@pytest.mark.slow
def test_limits_study(tmp_path):
    res = study_limits(tmp_path / "limits", sizes=(42,), seeds=(0,), base=QUICK, progress=False)
    v = by_variant(res)
    assert set(v) == {f"case{i}_{t}" for i in (1, 2, 3) for t in ("uniform", "time")}
    for i in (1, 2, 3):  # the time-optimal law is faster under the same limits
        assert v[f"case{i}_time"]["cycle_time_s_mean"] < v[f"case{i}_uniform"]["cycle_time_s_mean"]
    for i, (vmax, amax) in enumerate([(1000, 2000), (1000, 3000), (300, 3000)], start=1):
        e = v[f"case{i}_uniform"]  # the binding limit is reached, the other respected
        ratio = max(e["max_speed_mm_s_mean"] / vmax, e["max_acceleration_mm_s2_mean"] / amax)
        assert ratio == pytest.approx(1.0, rel=1e-6)
    assert np.isfinite(v["case1_uniform"]["ik_slowdown_mean"])
