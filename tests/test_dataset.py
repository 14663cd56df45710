"""Dataset engine: determinism across backends, resume after a kill, failures, refused settings."""

from __future__ import annotations

import fcntl
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from dataset_samples import flaky_sample, planner_sample, slow_sample

from cell.cli import main
from cell.dataset import (
    MANIFEST_SCHEMA,
    generate_dataset,
    read_manifest,
    rebuild_manifest,
    sample_seed,
)
from cell.errors import CellError, InputError

TESTS = Path(__file__).parent
ROOT = TESTS.parent
RUN_KEYS = ("wall_s", "timings_s", "host", "pid", "finished_utc")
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
    """Manifest rows without the run information (times, host, pid)."""
    return [{k: v for k, v in r.items() if k not in RUN_KEYS} for r in rows]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """5 planner samples made in this process (1 worker): the reference bytes."""
    out = tmp_path_factory.mktemp("ref") / "ds"
    res = generate_dataset(5, out, seed=42, workers=1, sample_fn=planner_sample, progress=False)
    assert (res.done, res.skipped, res.failed, res.workers) == (5, 0, 0, 1)
    return out


def test_sample_seed_depends_on_seed_and_index_only():
    seeds = [sample_seed(42, i) for i in range(100)]
    assert len(set(seeds)) == 100 and all(0 <= s < 2**63 for s in seeds)
    assert sample_seed(42, 7) == seeds[7] != sample_seed(43, 7)
    expected = int(np.random.SeedSequence(42, spawn_key=(7,)).generate_state(1, np.uint64)[0]) >> 1
    assert seeds[7] == expected


def test_manifest_rows_and_sample_alone(reference, tmp_path):
    rows = read_manifest(reference)
    assert [r["index"] for r in rows] == list(range(5))
    assert list(rows[0])[:len(MANIFEST_SCHEMA) - 1] == list(MANIFEST_SCHEMA)[:-1]
    for r in rows:
        assert r["status"] == "done" and r["error"] is None and r["seed"] == sample_seed(42, r["index"])
        assert r["files"] == ["knots.csv", "top.png", "trajectory.csv"]
        assert r["n_knots"] == 12 and r["duration_s"] > 0 and r["length_mm"] > 200
        assert set(r["timings_s"]) == {"knots", "plan", "write"} and r["wall_s"] > 0
    # A row's seed remakes its sample alone, byte for byte.
    planner_sample(3, rows[3]["seed"], tmp_path)
    for name in rows[3]["files"]:
        assert (tmp_path / name).read_bytes() == (reference / rows[3]["dir"] / name).read_bytes()
    record = json.loads((reference / "samples/000003/sample.json").read_text())
    assert record == {"index": 3, "seed": rows[3]["seed"], "files": rows[3]["files"],
                      "n_knots": 12, "duration_s": rows[3]["duration_s"], "length_mm": rows[3]["length_mm"]}
    settings = json.loads((reference / "dataset.json").read_text())
    assert settings["sample_fn"] == "dataset_samples.planner_sample" and settings["n"] == 5
    assert settings["manifest_schema"] == MANIFEST_SCHEMA
    assert leftovers(reference) == []


def test_two_local_workers_give_identical_files(reference, tmp_path):
    res = generate_dataset(5, tmp_path / "ds", seed=42, workers=2, sample_fn=planner_sample,
                           progress=False)
    assert (res.done, res.failed, res.workers, res.backend) == (5, 0, 2, "local")
    got, want = tree(tmp_path / "ds"), tree(reference)
    assert len(want) == 5 * 4 and got == want
    rows = read_manifest(res.manifest)
    assert stable(rows) == stable(read_manifest(reference))
    assert len({r["pid"] for r in rows}) <= 2 and os.getpid() not in {r["pid"] for r in rows}
    # The manifest is regenerated from the folders alone: same stable content.
    (tmp_path / "ds" / "log.jsonl").unlink()
    (tmp_path / "ds" / "manifest.jsonl").unlink()
    assert stable(read_manifest(rebuild_manifest(tmp_path / "ds"))) == stable(rows)
    assert all(r["wall_s"] is None for r in read_manifest(tmp_path / "ds"))


@pytest.mark.slow
def test_ray_backend_gives_identical_files(reference, tmp_path, monkeypatch):
    pytest.importorskip("ray")
    # The local Ray instance's workers inherit this environment: they can import dataset_samples.
    monkeypatch.setenv("PYTHONPATH", PYTHONPATH)
    res = generate_dataset(5, tmp_path / "ds", seed=42, backend="ray", workers=2,
                           sample_fn="dataset_samples.planner_sample", progress=False)
    assert (res.done, res.failed, res.workers, res.backend) == (5, 0, 2, "ray")
    assert tree(tmp_path / "ds") == tree(reference)
    assert stable(read_manifest(res.manifest)) == stable(read_manifest(reference))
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
    rows = read_manifest(out)
    assert [r["status"] for r in rows] == ["done", "failed", "done", "failed", "done"]
    assert rows[1]["error"] == "ValueError: bad sample 1"
    assert rows[1]["files"] == [] and rows[1]["dir"] is None
    assert sorted(p.name for p in (out / "samples").iterdir()) == ["000000", "000002", "000004"]
    assert leftovers(out) == []
    log = [json.loads(line) for line in (out / "log.jsonl").read_text().splitlines()]
    assert "raise ValueError" in log[1]["traceback"]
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
    assert [r["status"] for r in read_manifest(out)] == ["done"] * 5
    assert {p: p.stat().st_mtime_ns for p in before} == before  # complete samples untouched
    assert read_manifest(out)[1]["wall_s"] > 0  # run info of the retry, read past the cut line


def test_cli_reports_failures_with_exit_status_1(tmp_path, capsys):
    argv = ["dataset", "--n", "3", "--out", str(tmp_path / "ds"), "--workers", "1", "--no-progress",
            "--sample-fn", "dataset_samples.flaky_sample", "--param", "fail=[2]"]
    assert main(argv) == 1
    printed = capsys.readouterr().out
    assert "2/3 samples complete (2 made now, 0 found complete, 1 failed)" in printed
    assert "  2: ValueError: bad sample 2" in printed


def test_bad_fields_fail_only_that_sample(tmp_path):
    res = generate_dataset(2, tmp_path / "ds", seed=0, workers=1,
                           sample_fn="dataset_samples.bad_fields_sample", progress=False)
    assert res.failed == 2
    assert "not JSON-serialisable without NaN" in res.failures[0][1]


def test_crashed_worker_recorded_and_the_rest_made(tmp_path):
    res = generate_dataset(6, tmp_path / "ds", seed=1, workers=2, sample_fn=slow_sample,
                           sample_kwargs={"delay_s": 0.05, "crash": [2]}, progress=False)
    rows = read_manifest(res.manifest)
    assert rows[2]["status"] == "failed" and rows[2]["error"].startswith("worker process died")
    # Samples running beside the crash die with the pool (and are retried by a re-run); the pool
    # is remade for the rest.
    assert all(r["status"] == "done" or r["error"].startswith("worker process died") for r in rows)
    assert rows[5]["status"] == "done" and res.done == sum(r["status"] == "done" for r in rows) >= 3
    assert leftovers(tmp_path / "ds") == []


def test_resume_after_sigkill(tmp_path, capsys):
    out = tmp_path / "ds"
    argv = ["dataset", "--n", "10", "--out", str(out), "--seed", "5", "--no-progress",
            "--sample-fn", "dataset_samples.slow_sample", "--param", "delay_s=0.25"]
    proc = subprocess.Popen([sys.executable, "-m", "cell.cli", *argv, "--workers", "2"], cwd=ROOT,
                            env={**os.environ, "PYTHONPATH": PYTHONPATH}, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    try:
        deadline = time.monotonic() + 60
        while len(list((out / "samples").glob("0*"))) < 2:
            assert proc.poll() is None, proc.stderr.read().decode()
            assert time.monotonic() < deadline, "the run made no samples in 60 s"
            time.sleep(0.05)
        os.kill(proc.pid, signal.SIGKILL)  # the driver only: its workers must notice and exit
        proc.wait(10)
        deadline = time.monotonic() + 10
        while _group_alive(proc.pid):
            assert time.monotonic() < deadline, "worker processes outlived their killed driver"
            time.sleep(0.1)
    finally:
        if _group_alive(proc.pid):
            os.killpg(proc.pid, signal.SIGKILL)
        proc.stderr.close()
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
    rows = read_manifest(out)
    assert [r["index"] for r in rows] == list(range(10)) and {r["status"] for r in rows} == {"done"}


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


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
    with pytest.raises(InputError, match="holiday: not a sample folder"):
        generate_dataset(1, out, seed=0, workers=1, sample_fn=flaky_sample, progress=False)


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
    ({"n": 2.5}, "n must be an integer >= 1, got 2.5"),
    ({"seed": -1}, "seed must be an integer >= 0, got -1"),
    ({"backend": "spark"}, "unknown backend 'spark'; choose one of local, ray"),
    ({"workers": 0}, "workers must be an integer >= 1, got 0"),
    ({"ray_address": "auto"}, "ray_address='auto' needs backend='ray'"),
    ({"sample_fn": lambda i, s, d: {}}, "must be a top-level function of an importable module"),
    ({"sample_fn": nested_fn_factory()}, "must be a top-level function"),
    ({"sample_fn": "no_such_module.fn"}, "sample function no_such_module.fn cannot be imported"),
    ({"sample_fn": "dataset_samples.missing"}, "has no attribute 'missing'"),
    ({"sample_kwargs": {"x": float("nan")}}, "sample_kwargs must be JSON-serialisable without NaN"),
    ({"sample_kwargs": {"x": object()}}, "sample_kwargs must be JSON-serialisable"),
])
def test_bad_arguments(tmp_path, kwargs, message):
    kw = {"n": 2, "seed": 0, "sample_fn": flaky_sample, **kwargs}
    with pytest.raises(InputError, match=re.escape(message)):
        generate_dataset(kw.pop("n"), tmp_path / "ds", progress=False, **kw)
    assert not (tmp_path / "ds").exists()


@pytest.mark.slow
def test_real_cell_samples_are_deterministic_across_worker_counts(tmp_path):
    """The default sample (a full random cell cycle) on 2 workers, and one sample remade alone
    in this process: byte-identical files, and the manifest rows carry the headline numbers."""
    two = generate_dataset(2, tmp_path / "two", seed=5, workers=2, progress=False)
    assert (two.done, two.failed) == (2, 0)
    rows = read_manifest(tmp_path / "two")
    for r in rows:
        assert r["status"] == "done" and r["coverage"] > 0.95 and r["knot_error_max_mm"] < 1.0
        assert r["side"] in ("left", "right") and 35 <= r["size_eu"] <= 48
    files = tree(tmp_path / "two")
    for name in ("run/cloud.ply", "run/knots.csv", "run/knots_169.csv", "run/knots_43.csv",
                 "run/trajectory.csv", "run/bead.json", "run/bead_top.png", "run/sole.stl"):
        assert any(k.endswith(name) for k in files), name
    one = generate_dataset(1, tmp_path / "one", seed=5, workers=1, progress=False)
    assert one.done == 1
    for k, v in tree(tmp_path / "one").items():
        assert files[k] == v, k


def test_ray_missing_says_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray -> ImportError
    with pytest.raises(InputError, match=r"pip install \.\[ray\]"):
        generate_dataset(2, tmp_path / "ds", seed=0, backend="ray", sample_fn=flaky_sample, progress=False)
    assert read_manifest(tmp_path / "ds")[0]["status"] == "pending"


def test_cli_rejects_bad_values(tmp_path, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["dataset", "--n", "0", "--out", str(tmp_path / "ds")])
    assert exc.value.code == 2 and "must be an integer > 0, got 0" in capsys.readouterr().err
    assert main(["dataset", "--n", "2", "--out", str(tmp_path / "ds"), "--ray-address", "auto",
                 "--sample-fn", "dataset_samples.flaky_sample"]) == 2
    assert "ray_address='auto' needs backend='ray'" in capsys.readouterr().err
