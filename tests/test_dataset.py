"""Dataset engine: determinism across backends, resume after a kill or corruption, failures,
refused settings, the index, the loader, verification, signals."""

from __future__ import annotations

import contextlib
import fcntl
import io
import json
import os
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import hypothesis.extra.numpy as hnp
import hypothesis.strategies as st
import numpy as np
import pytest
from dataset_samples import array_sample, flaky_sample, planner_sample, slow_sample
from hypothesis import HealthCheck, given, settings

import cell.dataset
import cell.samplefile
from cell.cli import main
from cell.dataset import (
    INDEX_SCHEMA,
    MAX_SAMPLES,
    generate_dataset,
    read_index,
    sample_function,
    sample_seed,
    verify,
)
from cell.errors import CellError, InputError, LimitError

TESTS = Path(__file__).parent
ROOT = TESTS.parent
RUN_KEYS = ("wall_s", "cpu_s", "host", "pid", "node_id", "node_ip", "finished_utc")
# Subprocesses and Ray workers import dataset_samples through this.
PYTHONPATH = os.pathsep.join(filter(None, [str(TESTS), os.environ.get("PYTHONPATH")]))


def tree(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder/samples`` as {relative path: bytes}."""
    base = folder / "samples"
    return {p.relative_to(base).as_posix(): p.read_bytes() for p in sorted(base.rglob("*")) if p.is_file()}


def leftovers(folder: Path) -> list[str]:
    """Half-written things a finished run must not leave."""
    return sorted(p.name for p in [*(folder / "samples").glob(".tmp-*"), folder / ".work"] if p.exists())


def stable(rows: list[dict]) -> list[dict]:
    """Index rows without the run information (times, host, pid, node)."""
    return [{k: v for k, v in r.items() if k not in RUN_KEYS and not k.startswith("timings_s.")}
            for r in rows]


def cli(*argv: str, timeout: float = 120, **popen) -> subprocess.CompletedProcess:
    """``solecell`` in a subprocess (stdout, stderr as text)."""
    return subprocess.run([sys.executable, "-m", "cell.cli", *argv], cwd=ROOT, capture_output=True,
                          text=True, timeout=timeout, env={**os.environ, "PYTHONPATH": PYTHONPATH}, **popen)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """5 planner samples (run folders) made in this process (1 worker): the reference bytes."""
    out = tmp_path_factory.mktemp("ref") / "ds"
    res = generate_dataset(5, out, seed=42, workers=1, sample_fn=planner_sample, progress=False)
    assert (res.done, res.skipped, res.failed, res.workers, res.sample_format) == (5, 0, 0, 1, "run")
    return out


@pytest.fixture(scope="module")
def compact(tmp_path_factory):
    """6 compact (npz) samples made in this process: the reference of the default format."""
    out = tmp_path_factory.mktemp("npz") / "ds"
    res = generate_dataset(6, out, seed=9, workers=1, sample_fn=array_sample,
                           sample_kwargs={"n_points": 32}, progress=False)
    assert (res.done, res.failed, res.sample_format) == (6, 0, "npz")
    return out


def test_sample_seed_depends_on_seed_and_index_only():
    seeds = [sample_seed(42, i) for i in range(100)]
    assert len(set(seeds)) == 100 and all(0 <= s < 2**63 for s in seeds)
    assert sample_seed(42, 7) == seeds[7] != sample_seed(43, 7)
    expected = int(np.random.SeedSequence(42, spawn_key=(7,)).generate_state(1, np.uint64)[0]) >> 1
    assert seeds[7] == expected


def test_index_rows_and_sample_alone(reference, tmp_path):
    rows = read_index(reference)
    assert [r["index"] for r in rows] == list(range(5))
    fixed = [k for k in INDEX_SCHEMA if k not in ("timings_s.STAGE", "...")]
    assert list(rows[0])[:len(fixed)] == fixed
    for r in rows:
        assert r["status"] == "done" and r["error"] is None and r["seed"] == sample_seed(42, r["index"])
        assert r["file"] == f"samples/{r['index']:06d}" and r["node_id"] is None
        assert r["n_knots"] == 12 and r["duration_s"] > 0 and r["length_mm"] > 200
        assert {k for k in r if k.startswith("timings_s.")} == {"timings_s.knots", "timings_s.plan",
                                                                "timings_s.write"}
        assert r["wall_s"] > 0 and r["cpu_s"] > 0 and r["pid"] == os.getpid()
    # A row's seed remakes its sample alone, byte for byte.
    planner_sample(3, rows[3]["seed"], tmp_path)
    record = json.loads((reference / "samples/000003/sample.json").read_text())
    assert sorted(record["files"]) == ["knots.csv", "top.png", "trajectory.csv"]
    for name, listed in record["files"].items():
        data = (tmp_path / name).read_bytes()
        assert data == (reference / rows[3]["file"] / name).read_bytes()
        assert listed["size_bytes"] == len(data)
    assert record["index"] == 3 and record["seed"] == rows[3]["seed"]
    assert record["fields"] == {"n_knots": 12, "duration_s": rows[3]["duration_s"],
                                "length_mm": rows[3]["length_mm"]}
    size = (reference / "samples/000003/sample.json").stat().st_size + sum(
        v["size_bytes"] for v in record["files"].values())
    assert rows[3]["size_bytes"] == size
    settings = json.loads((reference / "dataset.json").read_text())
    assert settings["sample_fn"] == "dataset_samples.planner_sample" and settings["n"] == 5
    assert settings["index_schema"] == INDEX_SCHEMA and settings["sample_format"] == "run"
    assert leftovers(reference) == []


def test_two_local_workers_give_identical_files(reference, tmp_path):
    res = generate_dataset(5, tmp_path / "ds", seed=42, workers=2, sample_fn=planner_sample,
                           progress=False)
    assert (res.done, res.failed, res.workers, res.backend) == (5, 0, 2, "local")
    got, want = tree(tmp_path / "ds"), tree(reference)
    assert len(want) == 5 * 4 and got == want
    rows = read_index(tmp_path / "ds")
    assert stable(rows) == stable(read_index(reference))
    assert len({r["pid"] for r in rows}) <= 2 and os.getpid() not in {r["pid"] for r in rows}
    # The index is remade from the samples alone (no log): same stable content.
    (tmp_path / "ds" / "log.jsonl").unlink()
    (tmp_path / "ds" / "index.parquet").unlink()
    assert stable(read_index(tmp_path / "ds")) == stable(rows)
    assert all(r["wall_s"] is None for r in read_index(tmp_path / "ds"))


def test_compact_samples_are_identical_across_worker_counts_and_read_with_numpy(compact, tmp_path):
    res = generate_dataset(6, tmp_path / "ds", seed=9, workers=2, sample_fn=array_sample,
                           sample_kwargs={"n_points": 32}, progress=False)
    assert (res.done, res.workers) == (6, 2)
    assert tree(tmp_path / "ds") == tree(compact)
    assert sorted(tree(compact)) == [f"{i:06d}.npz" for i in range(6)]
    rows = read_index(compact)
    assert [r["sha256"] for r in read_index(tmp_path / "ds")] == [r["sha256"] for r in rows]
    # Plain numpy reads a sample: float32 arrays as the function made them, and one JSON entry.
    with np.load(compact / "samples/000004.npz") as npz:
        assert sorted(npz.files) == ["__meta__", "points_mm", "t_s"]
        points, meta = npz["points_mm"], json.loads(str(npz["__meta__"]))
    assert points.dtype == np.float32 and points.shape == (32, 3)
    assert meta["index"] == 4 and meta["seed"] == sample_seed(9, 4)
    assert meta["sample_fn"] == "dataset_samples.array_sample" and meta["params"] == {"n_points": 32}
    assert meta["fields"] == {"radius_mm": rows[4]["radius_mm"], "side": "left", "frame": "sample"}
    np.testing.assert_allclose(np.hypot(points[:, 0], points[:, 1]), rows[4]["radius_mm"], rtol=1e-6)
    assert rows[4]["size_bytes"] == (compact / "samples/000004.npz").stat().st_size
    assert {"radius_mm", "side", "frame", "timings_s.draw"} <= set(rows[4])


@pytest.mark.slow
def test_ray_backend_gives_identical_files(reference, compact, tmp_path, monkeypatch):
    pytest.importorskip("ray")
    # The local Ray instance's workers inherit this environment: they can import dataset_samples.
    monkeypatch.setenv("PYTHONPATH", PYTHONPATH)
    res = generate_dataset(5, tmp_path / "ds", seed=42, backend="ray", workers=2,
                           sample_fn="dataset_samples.planner_sample", progress=False)
    assert (res.done, res.failed, res.workers, res.backend) == (5, 0, 2, "ray")
    assert tree(tmp_path / "ds") == tree(reference)
    rows = read_index(tmp_path / "ds")
    assert stable(rows) == stable(read_index(reference))
    assert len({r["node_id"] for r in rows}) == 1 and rows[0]["node_id"]
    res = generate_dataset(6, tmp_path / "npz", seed=9, backend="ray", workers=2, sample_fn=array_sample,
                           sample_kwargs={"n_points": 32}, progress=False)
    assert res.done == 6 and tree(tmp_path / "npz") == tree(compact)
    import ray

    assert not ray.is_initialized()  # the instance the call started is shut down


def test_failed_samples_recorded_then_retried(tmp_path, capsys):
    marker = tmp_path / "fail-while-this-exists"
    marker.touch()
    out = tmp_path / "ds"
    kwargs = {"fail": [1, 3], "marker": str(marker)}
    res = generate_dataset(5, out, seed=7, workers=1, sample_fn=flaky_sample, sample_kwargs=kwargs,
                           progress=False)
    assert (res.done, res.failed, res.complete) == (3, 2, False)
    assert res.failures == ((1, "ValueError: bad sample 1"), (3, "ValueError: bad sample 3"))
    rows = read_index(out)
    assert [r["status"] for r in rows] == ["done", "failed", "done", "failed", "done"]
    assert rows[1]["error"] == "ValueError: bad sample 1"
    assert rows[1]["file"] is None and rows[1]["sha256"] is None and rows[1]["wall_s"] > 0
    assert sorted(p.name for p in (out / "samples").iterdir()) == ["000000", "000002", "000004"]
    assert leftovers(out) == []
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert "raise ValueError" in log[1]["traceback"]
    assert log[0]["sha256"] == rows[0]["sha256"] and log[0]["file"] == "samples/000000"
    # A kill can cut the log's last line: the next run must not lose its own lines to it.
    with open(out / "log.jsonl", "a") as f:
        f.write('{"index": 0, "sta')
    before = {p: p.stat().st_mtime_ns for p in (out / "samples").rglob("*")}
    marker.unlink()
    argv = ["dataset", "--n", "5", "--out", str(out), "--seed", "7", "--workers", "1", "--no-progress",
            "--sample-fn", "dataset_samples.flaky_sample", "--param", "fail=[1, 3]",
            "--param", f"marker={marker}"]
    assert main(argv) == 0
    printed = capsys.readouterr().out
    assert "5/5 samples complete (2 made now, 3 found complete, 0 failed)" in printed
    assert [r["status"] for r in read_index(out)] == ["done"] * 5
    assert {p: p.stat().st_mtime_ns for p in before} == before  # complete samples untouched
    assert read_index(out)[1]["wall_s"] > 0  # run info of the retry, read past the cut line
    assert read_index(out)[0]["wall_s"] > 0  # and of the first run, kept for samples found


def test_cli_reports_failures_with_exit_status_1(tmp_path, capsys):
    argv = ["dataset", "--n", "3", "--out", str(tmp_path / "ds"), "--workers", "1", "--no-progress",
            "--sample-fn", "dataset_samples.flaky_sample", "--param", "fail=[2]"]
    assert main(argv) == 1
    printed = capsys.readouterr().out
    assert "2/3 samples complete (2 made now, 0 found complete, 1 failed)" in printed
    assert "  2: ValueError: bad sample 2" in printed


def test_bad_results_fail_only_that_sample(tmp_path):
    res = generate_dataset(2, tmp_path / "ds", seed=0, workers=1,
                           sample_fn="dataset_samples.bad_fields_sample", progress=False)
    assert res.failed == 2
    assert "not JSON-serialisable without NaN" in res.failures[0][1]
    res = generate_dataset(2, tmp_path / "npz", seed=0, workers=1, sample_fn=array_sample,
                           sample_kwargs={"fail": [1]}, progress=False)
    assert res.failures == ((1, "ValueError: bad sample 1"),)


def test_crashed_worker_recorded_and_the_rest_made(tmp_path):
    res = generate_dataset(6, tmp_path / "ds", seed=1, workers=2, sample_fn=slow_sample,
                           sample_kwargs={"delay_s": 0.05, "crash": [2]}, progress=False)
    rows = read_index(tmp_path / "ds")
    assert rows[2]["status"] == "failed" and rows[2]["error"].startswith("worker process died")
    # Samples running beside the crash die with the pool (and are retried by a re-run); the pool
    # is remade for the rest.
    assert all(r["status"] == "done" or r["error"].startswith("worker process died") for r in rows)
    assert rows[5]["status"] == "done" and res.done == sum(r["status"] == "done" for r in rows) >= 3
    assert leftovers(tmp_path / "ds") == []


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _start_and_wait_for_samples(argv: list[str], out: Path, count: int) -> subprocess.Popen:
    """Start ``solecell`` ``argv`` in its own session; return once ``count`` samples are stored."""
    proc = subprocess.Popen([sys.executable, "-m", "cell.cli", *argv], cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": PYTHONPATH}, start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    deadline = time.monotonic() + 60
    while len(list((out / "samples").glob("0*"))) < count:
        assert proc.poll() is None, proc.stderr.read()
        assert time.monotonic() < deadline, "the run made no samples in 60 s"
        time.sleep(0.05)
    return proc


def _wait_group_gone(proc: subprocess.Popen) -> None:
    try:
        deadline = time.monotonic() + 10
        while _group_alive(proc.pid):
            assert time.monotonic() < deadline, "worker processes outlived their driver"
            time.sleep(0.1)
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)


def test_resume_after_sigkill(tmp_path, capsys):
    out = tmp_path / "ds"
    argv = ["dataset", "--n", "10", "--out", str(out), "--seed", "5", "--no-progress",
            "--sample-fn", "dataset_samples.slow_sample", "--param", "delay_s=0.25"]
    proc = _start_and_wait_for_samples([*argv, "--workers", "2"], out, 2)
    os.kill(proc.pid, signal.SIGKILL)  # the driver only: its workers must notice and exit
    proc.communicate(timeout=10)
    _wait_group_gone(proc)
    made = sorted(p.name for p in (out / "samples").glob("0*"))
    assert 2 <= len(made) < 10
    # What a kill in the middle of storing a sample would leave (its name is the one the store
    # of that sample uses, so it must be cleaned first).
    half = out / "samples" / f".tmp-{next(i for i in range(10) if f'{i:06d}' not in made):06d}"
    (half / "sub").mkdir(parents=True, exist_ok=True)
    (half / "sub" / "data.bin").write_bytes(b"half")

    assert main([*argv, "--workers", "1"]) == 0  # the worker count is no setting: any will do
    printed = capsys.readouterr().out
    assert f"10/10 samples complete ({10 - len(made)} made now, {len(made)} found complete" in printed
    assert leftovers(out) == []
    assert sorted(p.name for p in (out / "samples").iterdir()) == [f"{i:06d}" for i in range(10)]
    for i in range(10):
        folder = out / "samples" / f"{i:06d}"
        assert sorted(p.relative_to(folder).as_posix() for p in folder.rglob("*") if p.is_file()) \
            == ["sample.json", "sub/data.bin"]
        assert (folder / "sub/data.bin").read_bytes() == np.random.default_rng(sample_seed(5, i)).bytes(64)
    rows = read_index(out)
    assert [r["index"] for r in rows] == list(range(10)) and {r["status"] for r in rows} == {"done"}


def test_resume_checks_every_sample_and_remakes_what_fails(compact, reference, tmp_path, caplog):
    """Issue 12: a truncated, altered or deleted sample file, or a corrupt sample.json, is not
    "found complete": the resume names it, remakes it, and the set ends byte-identical."""
    import shutil

    npz = tmp_path / "npz"
    shutil.copytree(compact, npz)
    (npz / "samples/000001.npz").write_bytes((compact / "samples/000001.npz").read_bytes()[:-40])
    flipped = bytearray((compact / "samples/000002.npz").read_bytes())
    flipped[len(flipped) // 2] ^= 0xFF
    (npz / "samples/000002.npz").write_bytes(bytes(flipped))
    (npz / "samples/000003.npz").unlink()
    (npz / "samples/000004.npz").write_bytes((compact / "samples/000005.npz").read_bytes())  # another's
    res = generate_dataset(6, npz, seed=9, workers=1, sample_fn=array_sample,
                           sample_kwargs={"n_points": 32}, progress=False)
    assert (res.done, res.skipped, res.remade) == (4, 2, 3)
    assert tree(npz) == tree(compact)
    said = caplog.text
    assert "000001.npz: not a readable .npz sample" in said and "000002.npz" in said
    assert "000004.npz: is sample 5 (seed" in said and "remaking it" in said

    run = tmp_path / "run"
    shutil.copytree(reference, run)
    (run / "samples/000000/sample.json").write_text('{"index": 0, "se')  # cut by a kill
    (run / "samples/000001/knots.csv").unlink()
    (run / "samples/000002/trajectory.csv").write_text("t_s\n0\n")
    (run / "samples/000003/sample.json").unlink()
    (run / "samples/000004/notes.txt").write_text("mine")
    res = generate_dataset(5, run, seed=42, workers=1, sample_fn=planner_sample, progress=False)
    assert (res.done, res.skipped, res.remade) == (5, 0, 5)
    assert tree(run) == tree(reference)
    for said in ("000000: unreadable sample.json", "000001: knots.csv is missing",
                 "000002: trajectory.csv has 6 bytes, sample.json says", "000003: no sample.json",
                 "000004: file(s) not listed in sample.json: notes.txt"):
        assert said in caplog.text


def test_a_sample_altered_after_it_was_logged_is_remade(compact, tmp_path):
    """A sample that still loads but is not the file the run wrote (its sha256 in the log)."""
    import shutil

    out = tmp_path / "ds"
    shutil.copytree(compact, out)
    arrays, meta = cell.samplefile.decode_sample(out / "samples/000002.npz")
    arrays["points_mm"][0, 0] += 1.0
    (out / "samples/000002.npz").write_bytes(cell.samplefile.encode_sample(arrays, {
        k: meta[k] for k in ("index", "seed", "sample_fn", "params", "fields")}))
    res = generate_dataset(6, out, seed=9, workers=1, sample_fn=array_sample,
                           sample_kwargs={"n_points": 32}, progress=False)
    assert (res.done, res.remade) == (1, 1) and tree(out) == tree(compact)


def test_settings_mismatch_refused_and_nothing_touched(tmp_path):
    out = tmp_path / "ds"
    generate_dataset(2, out, seed=3, workers=1, sample_fn=flaky_sample, progress=False)
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    cases = [({"n": 3}, r"n=2 \(now 3\)"), ({"seed": 4}, r"seed=3 \(now 4\)"),
             ({"sample_fn": slow_sample}, r"sample_fn='dataset_samples.flaky_sample' \(now 'dataset_samples"),
             ({"sample_kwargs": {"fail": [0]}}, r"sample_kwargs=\{\} \(now \{'fail': \[0\]\}\)")]
    for change, message in cases:
        kw = {"n": 2, "seed": 3, "sample_fn": flaky_sample, **change}
        with pytest.raises(InputError, match=message):
            generate_dataset(kw.pop("n"), out, workers=1, progress=False, **kw)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before
    # Same settings, other backend or worker count: a resume, which finds everything done.
    res = generate_dataset(2, out, seed=3, workers=2, sample_fn=flaky_sample, progress=False)
    assert (res.done, res.skipped, res.failed) == (0, 2, 0)
    npz = tmp_path / "npz"
    generate_dataset(1, npz, seed=0, workers=1, sample_fn=array_sample, progress=False)
    with pytest.raises(InputError, match=r"sample_format='npz' \(now 'run'\)"):
        generate_dataset(1, npz, seed=0, workers=1, sample_fn=array_sample, sample_format="run",
                         progress=False)


def test_user_folders_are_never_taken_over(tmp_path):
    user = tmp_path / "mine"
    user.mkdir()
    (user / "notes.txt").write_text("keep me")
    with pytest.raises(InputError, match="not empty and has no dataset.json"):
        generate_dataset(2, user, seed=0, sample_fn=flaky_sample, progress=False)
    assert sorted(p.name for p in user.iterdir()) == ["notes.txt"]
    (tmp_path / "file").write_text("x")
    with pytest.raises(InputError, match="is not a folder"):
        generate_dataset(2, tmp_path / "file", seed=0, sample_fn=flaky_sample, progress=False)
    out = tmp_path / "ds"
    generate_dataset(1, out, seed=0, workers=1, sample_fn=flaky_sample, progress=False)
    (out / "samples" / "holiday").mkdir()
    with pytest.raises(InputError, match="holiday: not a sample of this dataset"):
        generate_dataset(1, out, seed=0, workers=1, sample_fn=flaky_sample, progress=False)
    assert (out / "samples" / "holiday").is_dir()


def test_a_second_run_on_the_same_folder_is_refused(tmp_path):
    out = tmp_path / "ds"
    generate_dataset(1, out, seed=0, workers=1, sample_fn=flaky_sample, progress=False)
    with open(out / ".lock", "a") as f:
        fcntl.flock(f, fcntl.LOCK_EX)
        with pytest.raises(CellError, match="another run is generating into"):
            generate_dataset(1, out, seed=0, workers=1, sample_fn=flaky_sample, progress=False)


def nested_fn_factory():
    def inner(index, seed, work_dir):
        return {}

    return inner


@pytest.mark.parametrize("kwargs, message", [
    ({"n": 0}, "n must be an integer >= 1, got 0"),
    ({"n": 2.5}, "n must be an integer, got 2.5"),
    ({"n": MAX_SAMPLES + 1}, f"n={MAX_SAMPLES + 1} is above the limit of {MAX_SAMPLES} samples"),
    ({"seed": -1}, "seed must be an integer >= 0, got -1"),
    ({"backend": "spark"}, "backend must be one of 'local', 'ray'; got 'spark'"),
    ({"workers": 0}, "workers must be an integer >= 1, got 0"),
    ({"ray_address": "auto"}, "ray_address='auto' needs backend='ray'"),
    ({"sample_fn": lambda i, s, d: {}}, "must be a top-level function of an importable module"),
    ({"sample_fn": nested_fn_factory()}, "must be a top-level function"),
    ({"sample_fn": "no_such_module.fn"}, "sample function no_such_module.fn cannot be imported"),
    ({"sample_fn": "dataset_samples.missing"}, "has no attribute 'missing'"),
    ({"sample_fn": "os.getcwd"}, "os.getcwd cannot be called as fn(index, seed, work_dir)"),
    ({"sample_kwargs": {"colour": "red"}}, "cannot be called as fn(index, seed, work_dir, colour=...): "
                                            "got an unexpected keyword argument 'colour'"),
    ({"sample_fn": array_sample, "sample_kwargs": {"n_points": 2}}, "n_points must be an integer >= 3"),
    ({"sample_fn": array_sample, "sample_kwargs": {"delay_s": "soon"}}, "delay_s must be a number"),
    ({"sample_format": "npz"}, "makes 'run' samples, not 'npz'"),
    ({"sample_format": "hdf5"}, "sample_format must be one of 'npz', 'run'; got 'hdf5'"),
    ({"sample_kwargs": {"x": float("nan")}}, "sample_kwargs must be JSON-serialisable without NaN"),
    ({"sample_kwargs": {"x": object()}}, "sample_kwargs must be JSON-serialisable"),
])
def test_bad_arguments_refused_before_anything_is_made(tmp_path, kwargs, message):
    kw = {"n": 2, "seed": 0, "sample_fn": flaky_sample, **kwargs}
    with pytest.raises(InputError, match=re.escape(message)):
        generate_dataset(kw.pop("n"), tmp_path / "ds", progress=False, **kw)
    assert not (tmp_path / "ds").exists()


def test_too_many_samples_says_the_estimate_and_the_limit(tmp_path, capsys):
    with pytest.raises(LimitError) as exc:
        generate_dataset(100_000_000, tmp_path / "ds", seed=0, sample_fn=flaky_sample, progress=False)
    assert (exc.value.name, exc.value.value) == ("n", 100_000_000)
    assert "about 440 GB of memory" in str(exc.value)
    assert main(["dataset", "--n", "100000000", "--out", str(tmp_path / "ds")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "n=100000000 is above the limit of 1000000 samples" in err
    assert not (tmp_path / "ds").exists()


def test_sample_function_declaration():
    with pytest.raises(InputError, match="sample format must be one of 'npz', 'run'; got 'csv'"):
        sample_function("csv")
    with pytest.raises(InputError, match="at least one format"):
        sample_function()
    assert array_sample.sample_formats == ("npz", "run") and callable(array_sample.validate_params)


@pytest.mark.slow
def test_real_cell_samples_are_deterministic_across_worker_counts(tmp_path):
    """The default sample (a full random cell cycle, compact) on 2 workers (one OpenMP thread
    each), and one sample remade in this process: byte-identical files, and the index rows carry
    the headline numbers."""
    two = generate_dataset(2, tmp_path / "two", seed=5, workers=2, progress=False)
    assert (two.done, two.failed, two.sample_format) == (2, 0, "npz")
    rows = read_index(tmp_path / "two")
    for r in rows:
        assert r["status"] == "done" and r["coverage"] > 0.95 and r["knot_error_max_mm"] < 1.0
        assert r["side"] in ("left", "right") and 35 <= r["size_eu"] <= 48
        assert r["pid"] != os.getpid() and 0 < r["size_bytes"] <= 2_000_000
    one = generate_dataset(1, tmp_path / "one", seed=5, workers=1, progress=False)
    assert one.done == 1
    assert tree(tmp_path / "one") == {k: v for k, v in tree(tmp_path / "two").items()
                                      if k == "000000.npz"}
    assert verify(tmp_path / "two").ok


def test_ray_missing_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(InputError, match=r"pip install \.\[ray\]"):
        generate_dataset(2, tmp_path / "ds", seed=0, backend="ray", sample_fn=flaky_sample, progress=False)
    assert not (tmp_path / "ds").exists()


def test_cli_rejects_bad_values(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["dataset", "--n", "0", "--out", str(tmp_path / "ds")])
    assert exc.value.code == 2 and "must be an integer > 0, got 0" in capsys.readouterr().err
    with pytest.raises(SystemExit) as exc:
        main(["dataset", "--out", str(tmp_path / "ds")])
    assert exc.value.code == 2 and "the following arguments are required: --n" in capsys.readouterr().err
    assert main(["dataset", "--n", "2", "--out", str(tmp_path / "ds"), "--ray-address", "auto",
                 "--sample-fn", "dataset_samples.flaky_sample"]) == 2
    assert "ray_address='auto' needs backend='ray'" in capsys.readouterr().err
    assert not (tmp_path / "ds").exists()


@pytest.mark.parametrize("param", ["colour=red", "n_points=2", "crash=oops"])
def test_cli_bad_param_exits_2_and_creates_nothing(tmp_path, capsys, param):
    """Issue 12: an unknown key or invalid value no longer exits 1 leaving an unusable folder."""
    out = tmp_path / "ds"
    argv = ["dataset", "--n", "2", "--out", str(out), "--workers", "1", "--no-progress",
            "--sample-fn", "dataset_samples.array_sample", "--param", param]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("solecell dataset: error: ")
    assert not out.exists()


def test_cli_sample_fn_that_is_not_a_sample_function(tmp_path, capsys):
    assert main(["dataset", "--n", "2", "--out", str(tmp_path / "ds"), "--sample-fn", "os.getcwd"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "os.getcwd cannot be called as fn(index, seed, work_dir)" in err
    assert not (tmp_path / "ds").exists()


# --- the loader ----------------------------------------------------------------------------------

def test_open_is_a_lazy_sequence_of_samples(compact, tmp_path):
    import shutil

    out = tmp_path / "ds"
    shutil.copytree(compact, out)
    ds = cell.dataset.open(out)
    assert len(ds) == 6 and repr(ds) == f"Dataset({str(out)!r}, 6 of 6 samples)"
    s = ds[4]
    assert set(s) == {"index", "seed", "radius_mm", "side", "frame", "points_mm", "t_s"}
    assert s["index"] == 4 and s["seed"] == sample_seed(9, 4) and s["points_mm"].shape == (32, 3)
    assert [x["index"] for x in ds] == list(range(6))
    assert [x["index"] for x in ds[1:5:2]] == [1, 3] and ds[-1]["index"] == 5
    left = ds.filter(side="left")
    assert [r["index"] for r in left.rows] == [0, 2, 4]
    big = ds.filter(lambda r: r["radius_mm"] > 60, side="left")
    assert [x["index"] for x in big] == [r["index"] for r in read_index(out)
                                         if r["radius_mm"] > 60 and r["side"] == "left"]
    np.testing.assert_array_equal(ds.column("radius_mm"), [r["radius_mm"] for r in read_index(out)])
    with pytest.raises(InputError, match="no index column"):
        ds.filter(colour="red")
    with pytest.raises(InputError, match="no index column 'colour'"):
        ds.column("colour")
    # Lazy: a file is read when its sample is asked for, not when the set is opened.
    (out / "samples/000003.npz").unlink()
    assert ds[2]["index"] == 2
    with pytest.raises(cell.samplefile.SampleFileError, match="000003.npz: cannot be read"):
        ds[3]
    # No index: rebuilt from the samples (the missing one is simply not in the set).
    (out / "index.parquet").unlink()
    again = cell.dataset.open(out)
    assert [r["index"] for r in again.rows] == [0, 1, 2, 4, 5]
    assert [r["status"] for r in read_index(out)] == ["done"] * 3 + ["pending"] + ["done"] * 2


def test_open_a_run_folder_set_with_arrays(tmp_path):
    out = tmp_path / "ds"
    generate_dataset(3, out, seed=2, workers=1, sample_fn=array_sample, sample_format="run",
                     sample_kwargs={"n_points": 8}, progress=False)
    assert sorted(tree(out)) == [f"{i:06d}/{f}" for i in range(3) for f in ("arrays.npz", "points.csv",
                                                                             "sample.json")]
    s = cell.dataset.open(out)[1]
    assert s["dir"] == out / "samples/000001" and s["points_mm"].shape == (8, 3) and s["side"] == "right"
    assert verify(out).ok


# --- verification --------------------------------------------------------------------------------

def test_verify_names_what_is_wrong(compact, tmp_path, capsys):
    import shutil

    out = tmp_path / "ds"
    shutil.copytree(compact, out)
    assert verify(out).ok
    assert main(["dataset", "verify", str(out)]) == 0
    said = capsys.readouterr().out
    assert said == f"{out}: all 6 samples match the index (size, sha256, loadable arrays)\n"
    arrays, meta = cell.samplefile.decode_sample(out / "samples/000001.npz")
    arrays["t_s"][-1] = 2.0  # a valid sample, but not the one indexed
    (out / "samples/000001.npz").write_bytes(cell.samplefile.encode_sample(arrays, {
        k: meta[k] for k in ("index", "seed", "sample_fn", "params", "fields")}))
    (out / "samples/000002.npz").write_bytes((out / "samples/000002.npz").read_bytes()[:100])
    (out / "samples/000003.npz").unlink()
    (out / "samples/000004.npz").write_bytes((out / "samples/000005.npz").read_bytes())
    (out / "samples/extra.npz").write_bytes(b"")
    (out / "samples/.tmp-000009.npz").write_bytes(b"")
    report = verify(out)
    assert not report.ok and report.checked == 2 and not report.rebuilt
    assert [p.split(":")[0] for p in report.problems] == [
        "sample 1", "sample 2", "sample 3", "sample 4", "samples/.tmp-000009.npz", "samples/extra.npz"]
    assert report.problems[0].endswith("(size differs)") or report.problems[0].endswith("(sha256 differs)")
    assert "000002.npz: not a readable .npz sample" in report.problems[1]
    assert "000003.npz: cannot be read" in report.problems[2]
    assert "is sample 5" in report.problems[3] and "interrupted run" in report.problems[4]
    assert main(["dataset", "verify", str(out)]) == 2
    captured = capsys.readouterr()
    assert captured.out.count("\n") == 6 and "sample 1:" in captured.out
    assert captured.err == f"solecell dataset: error: {out}: 6 problem(s), listed above; " \
                           "2/6 samples check out\n"


def test_verify_reports_missing_failed_and_pending_samples(tmp_path, capsys):
    out = tmp_path / "ds"
    generate_dataset(3, out, seed=0, workers=1, sample_fn=array_sample, sample_kwargs={"fail": [1]},
                     progress=False)
    (out / "index.parquet").unlink()
    report = verify(out)
    assert report.rebuilt and report.checked == 2
    assert report.problems == ("sample 1: failed: ValueError: bad sample 1",)
    assert main(["dataset", "verify", str(tmp_path)]) == 2
    assert "is not a dataset folder: no dataset.json" in capsys.readouterr().err


# --- output and signals --------------------------------------------------------------------------

def test_a_multi_worker_run_prints_only_its_own_lines(tmp_path):
    """Issue 12: no "resource_tracker: leaked semaphore objects" after a multi-worker run whose
    workers hold semaphores (tqdm's lock, as the cell's stage bar makes)."""
    out = tmp_path / "ds"
    done = cli("dataset", "--n", "4", "--out", str(out), "--workers", "2", "--no-progress",
               "--sample-fn", "dataset_samples.slow_sample", "--param", "delay_s=0.05")
    assert done.returncode == 0 and done.stderr == ""
    lines = done.stdout.splitlines()
    assert len(lines) == 2 and lines[0].startswith(f"{out}: 4/4 samples complete") and lines[1] == \
        f"index: {out}/index.parquet"


@pytest.mark.parametrize("signum, status, said, workers", [(signal.SIGTERM, 143, "terminated", "2"),
                                                           (signal.SIGINT, 130, "interrupted", "1")])
def test_signals_end_with_one_line_and_the_index_written(tmp_path, signum, status, said, workers):
    out = tmp_path / "ds"
    argv = ["dataset", "--n", "12", "--out", str(out), "--seed", "1", "--no-progress", "--workers",
            workers, "--sample-fn", "dataset_samples.slow_sample", "--param", "delay_s=0.2"]
    proc = _start_and_wait_for_samples(argv, out, 2)
    os.kill(proc.pid, signum)  # the driver only, as a terminal's Ctrl-C or a scheduler would
    stdout, stderr = proc.communicate(timeout=30)
    _wait_group_gone(proc)
    assert (proc.returncode, stdout, stderr) == (status, "", f"solecell dataset: {said}\n")
    rows = read_index(out)
    made = sum(r["status"] == "done" for r in rows)
    assert 2 <= made < 12 and {r["status"] for r in rows} <= {"done", "pending", "failed"}
    assert leftovers(out) == []
    argv[argv.index("--workers") + 1] = "1"
    assert main(argv) == 0
    assert {r["status"] for r in read_index(out)} == {"done"}


# --- Ray addresses -------------------------------------------------------------------------------

def test_bad_ray_address_fails_within_seconds_with_one_line(tmp_path):
    """Issue 12: a closed port gave ~20 gcs_client lines (and minutes of retries) before the error."""
    pytest.importorskip("ray")
    out = tmp_path / "ds"
    done = cli("dataset", "--n", "2", "--out", str(out), "--backend", "ray", "--ray-address", "127.0.0.1:1",
               "--sample-fn", "dataset_samples.flaky_sample", timeout=60)
    assert done.returncode == 2 and done.stdout == ""
    assert done.stderr == "solecell dataset: error: no Ray cluster at 127.0.0.1:1: Connection refused\n"
    assert not out.exists()


def test_a_port_that_is_not_ray_is_refused(tmp_path):
    pytest.importorskip("ray")
    with socket.socket() as server:
        server.bind(("127.0.0.1", 0))
        server.listen()

        def answer():  # an HTTP/1 server's reply to anything
            with contextlib.suppress(OSError), server.accept()[0] as conn:
                conn.recv(100)
                conn.sendall(b"HTTP/1.0 400 Bad request\r\n\r\n")

        threading.Thread(target=answer, daemon=True).start()
        address = f"127.0.0.1:{server.getsockname()[1]}"
        said = f"no Ray cluster at {address}: something answers there, but not Ray"
        with pytest.raises(CellError, match=said):
            generate_dataset(2, tmp_path / "ds", seed=0, backend="ray", ray_address=address,
                             sample_fn=flaky_sample, progress=False)
    with pytest.raises(InputError, match="ray_address must be HOST:PORT, ray://HOST:PORT or 'auto'"):
        generate_dataset(2, tmp_path / "ds", seed=0, backend="ray", ray_address="head-node",
                         sample_fn=flaky_sample, progress=False)
    assert not (tmp_path / "ds").exists()


# --- the sample file -----------------------------------------------------------------------------

META = {"index": 3, "seed": 11, "sample_fn": "pkg.fn", "params": {}, "fields": {"frame": "sole"}}
dtypes = st.sampled_from([np.float32, np.float64, np.int8, np.int32, np.int64, np.uint16, np.bool_])
arrays = st.dictionaries(
    st.from_regex(r"[a-z][a-z0-9_]{0,8}", fullmatch=True),
    dtypes.flatmap(lambda dt: hnp.arrays(dt, hnp.array_shapes(min_dims=0, max_dims=3, max_side=5),
                                         elements={"allow_nan": False, "allow_infinity": False}
                                         if np.dtype(dt).kind == "f" else None)),
    min_size=1, max_size=4)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(arrays)
def test_sample_round_trip_is_exact_and_deterministic(arrs):
    data = cell.samplefile.encode_sample(arrs, META)
    assert cell.samplefile.encode_sample(dict(reversed(list(arrs.items()))), META) == data
    got, meta = cell.samplefile.decode_sample(data)
    assert sorted(got) == sorted(arrs) and meta["fields"] == {"frame": "sole"}
    for name, a in arrs.items():
        assert got[name].dtype == a.dtype and got[name].shape == a.shape
        np.testing.assert_array_equal(got[name], a)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_no_flipped_bit_changes_the_data_unnoticed(seed):
    """Every single-bit flip either makes the sample unreadable (CRC, structure) or leaves its
    arrays and meta as they were (zip header bytes no reader uses): what the sha256 is for."""
    rng = np.random.default_rng(seed)
    arrs = {"points_mm": rng.normal(0, 100, (6, 3)).astype(np.float32), "flag": rng.random(4) > 0.5}
    data = cell.samplefile.encode_sample(arrs, META)
    for pos in rng.choice(len(data), 120, replace=False):
        flipped = bytearray(data)
        flipped[pos] ^= 1 << int(rng.integers(8))
        try:
            got, meta = cell.samplefile.decode_sample(bytes(flipped))
        except cell.samplefile.SampleFileError:
            continue
        assert meta == cell.samplefile.decode_sample(data)[1]
        assert all(np.array_equal(got[k], arrs[k]) for k in arrs), f"byte {pos}"


@pytest.mark.parametrize("arrs, message", [
    ({}, "non-empty dict"),
    ({"x": np.array(["a"])}, "array x has dtype <U1; a sample stores numbers or bools only"),
    ({"x": np.array([1.0, np.nan])}, "array x has 1 non-finite value(s)"),
    ({"__meta__": np.zeros(2)}, "array name '__meta__' must be a Python identifier not starting"),
    ({"two words": np.zeros(2)}, "array name 'two words'"),
    ({"frame": np.zeros(2)}, "name(s) frame used by both an array and a field"),
])
def test_bad_arrays_refused(arrs, message):
    with pytest.raises(InputError, match=re.escape(message)):
        cell.samplefile.encode_sample(arrs, META)


def test_decode_names_what_is_wrong(tmp_path):
    good = cell.samplefile.encode_sample({"a": np.arange(3.0)}, META)
    cases = [(good[:50], "not a readable .npz sample"), (b"", "not a readable .npz sample")]
    buf = io.BytesIO()
    np.savez_compressed(buf, a=np.arange(3.0))
    cases.append((buf.getvalue(), "no valid __meta__ entry"))
    buf = io.BytesIO()
    np.savez_compressed(buf, __meta__=np.array(json.dumps({"format": "other/9"})), a=np.arange(3.0))
    cases.append((buf.getvalue(), "format 'other/9', expected 'solecell-sample/1'"))
    buf = io.BytesIO()
    meta = {"format": "solecell-sample/1", "arrays": {"a": {"dtype": "<f4", "shape": [3]}}}
    np.savez_compressed(buf, __meta__=np.array(json.dumps(meta)), a=np.arange(3.0))
    cases.append((buf.getvalue(), "array a is <f8 [3], its __meta__ says <f4 [3]"))
    buf = io.BytesIO()
    np.savez_compressed(buf, __meta__=np.array(json.dumps({**meta, "arrays": {}})), a=np.arange(3.0))
    cases.append((buf.getvalue(), "holds arrays ['a'], its __meta__ lists []"))
    for data, message in cases:
        path = tmp_path / "s.npz"
        path.write_bytes(data)
        with pytest.raises(cell.samplefile.SampleFileError, match=re.escape(message)) as exc:
            cell.samplefile.decode_sample(path)
        assert exc.value.path == path and message in exc.value.reason
    with pytest.raises(cell.samplefile.SampleFileError, match="cannot be read"):
        cell.samplefile.decode_sample(tmp_path / "missing.npz")
