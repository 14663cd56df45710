"""The cell's dataset sample (cell.datasample): the compact cloud's encoding, the rim labels, the
parameter check, and (slow) real samples against the cycle they came from, the run format and
the README's loader example."""

from __future__ import annotations

import re
from pathlib import Path
from types import SimpleNamespace

import hypothesis.strategies as st
import numpy as np
import pytest
from hypothesis import given, settings

import cell.dataset
from cell.datasample import (
    _encode_cloud,
    _points,
    _rim_labels,
    cell_sample,
    decode,
    sample_settings,
    sole_mesh,
)
from cell.dataset import generate_dataset, read_index, sample_seed
from cell.errors import InputError
from cell.geometry import project_to_loop
from cell.samplefile import decode_sample, encode_sample
from cell.scanner import ScannerConfig

ROOT = Path(__file__).parent.parent


def fake_scan(rng, cfg: ScannerConfig, n_profiles: int, per: int):
    """Points as the profiler makes them: on laser rays from (0, 0, h), range noise along the
    ray, heights in 0.01 mm steps, stitched at belt x = -encoder, profile by profile."""
    h, half = cfg.stand_off_mm, cfg.field_mm / 2
    ray_y = np.linspace(-half, half, cfg.n_rays)
    profile = np.sort(rng.integers(0, n_profiles, n_profiles * per))
    ray = rng.integers(0, cfg.n_rays, len(profile))
    z_true = rng.uniform(-0.3, 60.0, len(profile))
    unit = np.column_stack([1.02 * ray_y[ray], np.full(len(ray), -1.02 * h)])
    unit /= np.linalg.norm(unit, axis=1, keepdims=True)
    rho = (h - z_true) / -unit[:, 1] + rng.normal(0, cfg.noise_mm, len(ray))  # along the ray
    y, z = rho * unit[:, 0], h + rho * unit[:, 1]
    z = np.rint(z / 0.01) * 0.01
    enc = np.cumsum(rng.uniform(0.3, 0.5, n_profiles))
    pts = np.column_stack([-enc[profile], y, z])
    return SimpleNamespace(points_belt=pts, profile=profile.astype(np.int32), scanner=cfg,
                           profile_encoder_mm=enc)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), spacing=st.sampled_from([0.25, 0.5, 1.0]),
       noise=st.floats(0.0, 0.5))
def test_compact_cloud_decodes_to_the_scan(seed, spacing, noise):
    rng = np.random.default_rng(seed)
    cfg = ScannerConfig(spacing_mm=spacing, noise_mm=noise)
    scan = fake_scan(rng, cfg, n_profiles=40, per=30)
    enc = _encode_cloud(scan)
    back = _points(enc, cfg.stand_off_mm)
    assert np.abs(back - scan.points_belt).max() <= 0.5e-3  # y to 0.5 um, x and z exact
    np.testing.assert_array_equal(back[:, [0, 2]], scan.points_belt[:, [0, 2]])
    assert np.abs(enc["cloud_dy_um"]).max() <= 2  # y is its ray's at the height but 2 um
    assert enc["cloud_z_10um"].dtype == np.int16 and enc["profile_points"].sum() == len(back)


def test_compact_cloud_refuses_what_it_cannot_hold():
    rng = np.random.default_rng(1)
    scan = fake_scan(rng, ScannerConfig(quantisation_mm=0.0), 5, 10)
    with pytest.raises(InputError, match="0.01 mm height steps"):
        _encode_cloud(scan)
    scan = fake_scan(rng, ScannerConfig(), 5, 10)
    scan.points_belt[3, 0] += 0.2  # off its profile
    with pytest.raises(InputError, match="decodes"):
        _encode_cloud(scan)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), clip=st.floats(0.5, 30.0), radius=st.floats(10, 80))
def test_rim_labels_are_the_exact_distance_clipped(seed, clip, radius):
    rng = np.random.default_rng(seed)
    a = np.sort(rng.uniform(0, 2 * np.pi, 300))
    rim = np.column_stack([radius * np.cos(a), 0.6 * radius * np.sin(a), rng.uniform(0, 3, 300)])
    pts = rng.uniform(-1.5 * radius, 1.5 * radius, (2000, 3)) * [1, 0.7, 0.05]
    dist, index = _rim_labels(pts, rim, min(1.0, clip), clip)
    exact, seg, frac = project_to_loop(pts, rim)
    assert dist.dtype == np.float16 and index.dtype == np.int16
    np.testing.assert_allclose(dist, np.minimum(exact, clip), rtol=1e-3, atol=1e-6)
    near = exact <= min(1.0, clip)
    np.testing.assert_array_equal(index >= 0, near)
    np.testing.assert_array_equal(index[near], np.rint(seg + frac)[near].astype(int) % len(rim))


@pytest.mark.parametrize("params, message", [
    ({"n_knots": 3}, "n_knots"),
    ({"knot_sets": []}, "knot_sets"),
    ({"knot_sets": [169, "x"]}, r"knot_sets\[\]"),
    ({"rim_tol_mm": 0}, "rim_tol_mm"),
    ({"rim_tol_mm": 20, "rim_clip_mm": 10}, "rim_tol_mm"),
    ({"mesh": "no/such.stl"}, "mesh"),
    ({"colour": "red"}, "colour"),
])
def test_bad_params_are_refused_before_anything_is_made(tmp_path, params, message):
    with pytest.raises(InputError, match=message):
        generate_dataset(2, tmp_path / "ds", seed=0, workers=1, sample_kwargs=params, progress=False)
    assert not (tmp_path / "ds").exists()


def test_default_sample_function_and_old_name():
    import cell.cellrun

    assert cell.dataset.DEFAULT_SAMPLE_FN == "cell.datasample.cell_sample"
    assert cell.cellrun.dataset_sample is cell_sample
    assert cell_sample.sample_formats == ("npz", "run") and cell_sample.load_sample is decode
    s = sample_settings(7)
    assert s.random_sole and s.random_pose and s.scanner.spacing_mm == 0.5
    assert s.scanner.rate_hz == 250.0 and 0.02 <= s.scanner.noise_mm <= 0.1
    assert sample_settings(7) == s  # from the seed alone


# --- real samples ---------------------------------------------------------------------------------

@pytest.fixture(scope="module")
def real(tmp_path_factory):
    """A dataset of 3 real samples (1 worker), and the cycle of sample 0 simulated directly."""
    from cell.cellrun import simulate
    from cell.world import World

    out = tmp_path_factory.mktemp("cell") / "ds"
    res = generate_dataset(3, out, seed=3, workers=1, progress=False)
    assert res.complete and res.sample_format == "npz"
    with World() as world:
        cycle = simulate(sample_settings(sample_seed(3, 0)), world, also_knots=(169, 43))
    return out, cycle


@pytest.mark.slow
def test_real_sample_holds_the_cycle(real):
    out, cyc = real
    rows = read_index(out)
    assert all(r["size_bytes"] <= 2_000_000 for r in rows)  # the target
    s = cell.dataset.open(out)[0]
    pts = cyc.scan.points_belt
    assert s["points_mm"].dtype == np.float32 and s["points_mm"].shape == pts.shape
    assert np.abs(s["points_mm"] - pts).max() <= 1e-3
    np.testing.assert_array_equal(s["on_sole"], cyc.scan.on_sole)
    np.testing.assert_array_equal(s["cloud_profile"], cyc.scan.profile)
    rim = cyc.pose.to_belt(cyc.sole.rim)
    d = np.minimum(project_to_loop(pts, rim)[0], 10.0)
    np.testing.assert_allclose(s["rim_distance_mm"], d, rtol=1e-3, atol=1e-6)
    assert 0 < (s["rim_index"] >= 0).sum() < (d < 10).sum()
    np.testing.assert_allclose(s["rim_mm"], rim, atol=1e-4)
    for n in (169, 85, 43):
        k = cyc.knot_sets[n]
        np.testing.assert_allclose(s[f"knots{n}_mm"], k.positions, atol=1e-4)
        np.testing.assert_allclose(s[f"knots{n}_normals"], k.normals, atol=1e-6)
    t = cyc.trajectory.times(cyc.settings.rate_hz)
    np.testing.assert_allclose(s["trajectory_mm"], cyc.trajectory.sample(t)[0], atol=1e-3)
    np.testing.assert_allclose(s["joints_rad"], cyc.joints.q_rad, atol=1e-6)
    np.testing.assert_allclose(s["droplets_mm"], cyc.deposit.points_mm, atol=1e-3)
    np.testing.assert_array_equal(s["bead_covered"], cyc.bead.covered)
    # fields: headline metrics, sole, pose and settings (index columns too)
    for k, v in cyc.summary.items():
        assert s[k] == pytest.approx(v) if isinstance(v, float) else s[k] == v
        assert rows[0][k] == s[k]
    assert s["sole"]["size_eu"] == cyc.sole.spec.size_eu == rows[0]["sole.size_eu"]
    assert s["pose"]["yaw_deg"] == cyc.pose.yaw_deg == rows[0]["pose.yaw_deg"]
    assert s["settings"]["scanner"]["noise_mm"] == s["noise_mm"] == rows[0]["settings.scanner.noise_mm"]
    # the mesh is not stored: it is remade from the sole's parameters, the same to the bit
    assert "mesh_vertices_mm" not in s
    vertices, faces = sole_mesh(s)
    np.testing.assert_array_equal(vertices, cyc.sole.vertices)
    np.testing.assert_array_equal(faces, cyc.sole.faces)


@pytest.mark.slow
def test_real_sample_is_the_same_bytes_from_its_seed(real):
    out, _ = real
    row = read_index(out)[1]
    remade = cell_sample(1, row["seed"], None)
    arrays, meta = decode_sample(out / row["file"])
    data = encode_sample(remade["arrays"], {k: meta[k] for k in
                                            ("index", "seed", "sample_fn", "params", "fields")})
    assert data == (out / row["file"]).read_bytes()


@pytest.mark.slow
def test_run_format_keeps_the_run_folder(tmp_path):
    out = tmp_path / "ds"
    res = generate_dataset(1, out, seed=5, workers=1, sample_format="run", progress=False)
    assert res.complete and res.sample_format == "run"
    run = out / "samples/000000/run"
    for name in ("cloud.ply", "knots.csv", "knots_169.csv", "knots_43.csv", "joints.csv",
                 "bead.json", "sole_knots.png", "report.md"):
        assert (run / name).is_file(), name
    assert not (run / "replay.html").exists()
    assert cell.dataset.verify(out).ok


@pytest.mark.slow
def test_readme_training_example_runs_on_real_samples(real):
    out, _ = real
    text = (ROOT / "README.md").read_text()
    block = re.search(r"<!-- training example -->\n```python\n(.*?)```", text, re.S).group(1)
    scope = {"__name__": "readme"}
    exec(block.replace('"sets/demo"', repr(str(out))), scope)
    rows = [r for r in read_index(out) if r["status"] == "done" and r["coverage"] > 0.5]
    xs, ys = zip(*scope["seen"], strict=True)
    assert sum(len(x) for x in xs) == 2 * len(rows) > 0  # two epochs of every sample kept
    assert all(x.shape[1:] == (4096, 3) and x.dtype == np.float32 for x in xs)
    assert all(y.shape == x.shape[:2] and 0 <= y.min() and y.max() <= 10 for x, y in zip(xs, ys, strict=True))
