"""Faults a user meets (issue 12): bad output paths, special files, read-only and full disks;
errors and signals at the CLI boundary; work too large to do; settings of the wrong type; parts
that are not soles; misleading messages; libraries' own output. Each class exits 2 (130, 143)
with one line naming what is wrong, leaves nothing under a final name, and is pinned here by a
test that fails on the code before the fix."""

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import numpy as np
import pytest
import trimesh

from cell import cellrun, runfolder
from cell.cellrun import RunSettings
from cell.cli import main
from cell.errors import (
    CellWarning,
    InputError,
    KnotError,
    MeshError,
    OutputError,
    OutputExistsError,
    ScanError,
)
from cell.io import atomic_path, check_writable, write_csv, write_json, write_point_cloud
from cell.sole import SoleSpec, load_sole, make_sole


@contextlib.contextmanager
def tmpfs(path: Path, size: str = "256k", options: str = ""):
    """A small tmpfs at ``path`` (root only; the test skips where mounting is not allowed)."""
    path.mkdir()
    opts = f"size={size}" + (f",{options}" if options else "")
    if os.geteuid() != 0 or subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs",
                                            str(path)], capture_output=True).returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield path
    finally:
        subprocess.run(["umount", "-l", str(path)], check=False)


def _names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.parametrize("make, match", [
    (lambda d: "", "empty"),
    (lambda d: str(d) + os.sep, "is a folder"),
    (lambda d: str(d / "sub") + os.sep, "is a folder"),
    (lambda d: d, "is a folder"),
    (lambda d: (d / "afile").write_text("x") and d / "afile" / "out.csv", "is not a folder"),
])
def test_paths_that_are_not_files_are_refused(tmp_path, make, match):
    with pytest.raises(OutputError, match=match):
        write_csv(make(tmp_path), ["t_s"], np.zeros((2, 1)), force=True)


def test_special_files_are_never_replaced(tmp_path):
    fifo = tmp_path / "pipe.csv"
    os.mkfifo(fifo)
    link = tmp_path / "link.json"
    (tmp_path / "target.json").write_text("{}")
    link.symlink_to(tmp_path / "target.json")
    for target in (fifo, link, Path("/dev/null")):
        with pytest.raises(OutputError, match="not a regular file"):
            check_writable(target, force=True)
    with pytest.raises(OutputError, match="not a regular file"):
        write_json(link, {"a": 1}, force=True)
    assert fifo.is_fifo() and link.is_symlink() and (tmp_path / "target.json").read_text() == "{}"


def test_regular_files_need_force_and_are_replaced_whole(tmp_path):
    out = tmp_path / "a.csv"
    write_csv(out, ["t_s"], np.zeros((2, 1)))
    with pytest.raises(OutputExistsError):
        write_csv(out, ["t_s"], np.ones((2, 1)))
    write_csv(out, ["t_s"], np.ones((3, 1)), force=True)
    assert out.read_text().splitlines() == ["t_s", "1", "1", "1"]
    assert _names(tmp_path) == ["a.csv"]


def test_an_error_inside_the_writer_leaves_nothing(tmp_path):
    with pytest.raises(RuntimeError), atomic_path(tmp_path / "x.txt") as tmp:
        tmp.write_text("half")
        raise RuntimeError("writer failed")
    with pytest.raises(OutputError, match="nothing was written"), atomic_path(tmp_path / "y.txt"):
        pass
    assert _names(tmp_path) == []


def test_read_only_filesystem(tmp_path):
    with tmpfs(tmp_path / "ro", options="ro") as ro:
        with pytest.raises(OutputError, match="not writable"):
            write_json(ro / "a.json", {"a": 1})


def test_full_disk_never_leaves_a_truncated_file(tmp_path):
    pts = np.random.default_rng(0).normal(size=(40_000, 3))  # ~1 MB as binary PLY
    with tmpfs(tmp_path / "small") as small:
        with pytest.raises(OutputError, match=r"cannot write .*c\.ply: .*(disk full|No space)"):
            write_point_cloud(small / "c.ply", pts)
        with pytest.raises(OutputError, match=r"cannot write .*t\.csv: No space left on device"):
            write_csv(small / "t.csv", ["x_mm", "y_mm", "z_mm"], pts)
        assert _names(small) == []  # no file under a final name, no temp file either
        write_point_cloud(small / "ok.ply", pts[:1000])  # what fits is written and verified
        from cell.io import read_point_cloud

        np.testing.assert_array_equal(read_point_cloud(small / "ok.ply"), pts[:1000])


def test_cli_reports_a_bad_output_in_one_line(tmp_path, capsys):
    knots = tmp_path / "k.csv"
    write_csv(knots, ["x_mm", "y_mm", "z_mm"],
              np.array([[0, 0, 0], [100, 0, 0], [100, 100, 0], [0, 100, 0.0]]))
    for out, match in ((tmp_path, "is a folder"), (str(tmp_path / "new") + "/", "is a folder"),
                       ("", "empty")):
        assert main(["plan", str(knots), "-o", str(out), "--force"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and match in err[0], err


# =============================================================================================
# Issue 12, the classes beyond the files: each test fails on the code before the fix.
# =============================================================================================
ROOT = Path(__file__).resolve().parents[1]


def _cli(*argv, env=None, timeout=300):
    """``solecell argv`` in a fresh interpreter: what reaches file descriptors 1 and 2."""
    return subprocess.run([sys.executable, "-m", "cell.cli", *argv], capture_output=True,
                          text=True, timeout=timeout, cwd=ROOT,
                          env={**os.environ, "PYTHONPATH": str(ROOT), **(env or {})})


def _err_line(capsys) -> str:
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1, err
    return err[0]


def _knots_csv(path: Path, knots) -> Path:
    write_csv(path, ["x_mm", "y_mm", "z_mm"], np.asarray(knots, float))
    return path


SQUARE = [[0, 0, 0], [100, 0, 0], [100, 100, 0], [0, 100, 0]]


@pytest.fixture(scope="module")
def sole_stl(tmp_path_factory):
    """A parametric sole (with a cup edge and a bump) saved as STL, and its ground truth."""
    sole = make_sole(SoleSpec(side="left", cup_height_mm=2.0, bumps=((0.5, 0.1, 0.5, 10.0),)),
                     margin_mm=3.0)
    folder = tmp_path_factory.mktemp("sole")
    sole.save(folder)
    return folder / "sole.stl", sole


@pytest.fixture(scope="module")
def coarse_cloud():
    """A coarse scan of the default sole (sole frame, belt included) and the sole."""
    from cell.scanner import ScannerConfig, scan

    sole = make_sole(SoleSpec())
    s = scan(sole, scanner=ScannerConfig(spacing_mm=0.5, rate_hz=250.0).ideal(),
             rng=np.random.default_rng(0))
    return s.points("sole"), sole


# -- 1. the CLI boundary: any error is one line and exit 2; signals 130/143; no partial run -----
@pytest.mark.parametrize("exc, said", [
    (PermissionError(13, "Permission denied", "/data/out.csv"), "/data/out.csv: Permission denied"),
    (RuntimeError("[Open3D Error] (x) something\n  deep inside"), "RuntimeError: [Open3D Error]"),
    (MemoryError(), "out of memory"),
    (ValueError("operands could not be broadcast"), "ValueError: operands could not"),
])
def test_any_error_at_the_cli_boundary_is_one_line_and_exit_2(tmp_path, capsys, monkeypatch,
                                                             exc, said):
    def boom(*args, **kwargs):
        raise exc

    monkeypatch.setattr("cell.planner.plan", boom)
    knots = _knots_csv(tmp_path / "k.csv", SQUARE)
    assert main(["plan", str(knots), "-o", str(tmp_path / "t.csv"), "--closed", "paper"]) == 2
    line = _err_line(capsys)
    assert line.startswith("solecell plan: error: ") and said in line, line
    assert not (tmp_path / "t.csv").exists()


@pytest.mark.parametrize("signum, status, said", [(signal.SIGTERM, 143, "terminated"),
                                                  (signal.SIGINT, 130, "interrupted")])
def test_signals_end_a_run_with_one_line_and_nothing_left(tmp_path, capsys, monkeypatch,
                                                          signum, status, said):
    """SIGTERM used to end ``solecell run`` silently (and leave its folder); now every command
    unwinds: the partial run folder is removed, one line, 143 / 130."""
    seen = []

    def interrupted(settings, world, **kwargs):
        seen.extend(p.name for p in tmp_path.iterdir())  # the partial folder exists now
        os.kill(os.getpid(), signum)
        raise AssertionError("the signal should have unwound the run")  # pragma: no cover

    monkeypatch.setattr(cellrun, "simulate", interrupted)
    assert main(["run", "--out", str(tmp_path / "r"), "--no-progress"]) == status
    assert seen == [f".r.partial-{os.getpid()}"]
    assert capsys.readouterr().err == f"solecell run: {said}\n"
    assert _names(tmp_path) == []


@pytest.mark.parametrize("signum, status, said", [(signal.SIGTERM, 143, "terminated"),
                                                  (signal.SIGINT, 130, "interrupted")])
@pytest.mark.parametrize("argv", [["sole", "-o", "{d}/s"],
                                  ["plan", "{d}/k.csv", "-o", "{d}/t.csv", "--closed", "paper"]])
def test_signals_end_every_command_with_one_line_and_no_file(tmp_path, capsys, monkeypatch,
                                                             argv, signum, status, said):
    """The signal arrives as the first output is about to take its final name: the command ends
    with one line and 143 / 130, and neither that file nor its temporary is left."""
    _knots_csv(tmp_path / "k.csv", SQUARE)
    before = _names(tmp_path)
    real = os.replace

    def interrupted(src, dst, *args, **kwargs):
        if Path(dst).parent.is_relative_to(tmp_path):
            os.kill(os.getpid(), signum)
        return real(src, dst, *args, **kwargs)  # pragma: no cover

    monkeypatch.setattr(os, "replace", interrupted)
    argv = [a.format(d=tmp_path) for a in argv]
    assert main(argv) == status
    assert capsys.readouterr().err == f"solecell {argv[0]}: {said}\n"
    assert [p for p in tmp_path.rglob("*") if p.is_file() and p.name != "k.csv"] == []
    assert set(_names(tmp_path)) - set(before) <= {"s"}


def test_stale_partial_runs_of_dead_processes_are_removed(tmp_path):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    stale, live, other = (tmp_path / f".r.partial-{dead}", tmp_path / ".r.partial-1",
                          tmp_path / f".q.partial-{dead}")
    for folder in (stale, live, other):
        folder.mkdir()
        (folder / "settings.json").write_text("{}")
    assert runfolder.clean_stale(tmp_path / "r") == [stale]
    assert _names(tmp_path) == [f".q.partial-{dead}", ".r.partial-1"]  # alive, or not ours
    # a replaced run whose replacement was cut short comes back
    old = tmp_path / f".r.old-{dead}"
    old.mkdir()
    runfolder.clean_stale(tmp_path / "r")
    assert (tmp_path / "r").is_dir() and not old.exists()


def test_the_next_run_removes_what_a_killed_run_left(tmp_path, capsys, monkeypatch):
    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True).stdout.strip()
    (tmp_path / f".r.partial-{dead}").mkdir()  # as SIGKILL leaves it
    (tmp_path / f".r.partial-{dead}" / "cloud.ply").write_text("half")

    def fails(settings, world, **kwargs):
        raise cellrun.CellError("a stage failed")

    monkeypatch.setattr(cellrun, "simulate", fails)
    assert main(["run", "--out", str(tmp_path / "r"), "--no-progress"]) == 2
    assert _err_line(capsys) == "solecell run: error: a stage failed"
    assert _names(tmp_path) == []


def _fake_run(folder: Path, settings: RunSettings, files=("knots.csv",)) -> Path:
    """A run folder as write_run leaves it, without running the cell."""
    folder.mkdir()
    write_json(folder / "settings.json", {"settings": settings.to_dict()})
    for name in files:
        (folder / name).write_text("x_mm\n1\n")
    write_json(folder / "summary.json", {"headline": {}, "files": {
        n: {"path": n, "frame": "-"} for n in (*files, "settings.json")}})
    (folder / "report.md").write_text("# SoleCell run\n")
    return folder


def test_run_force_replaces_a_run_folder_and_never_another(tmp_path, capsys, monkeypatch):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("mine")
    run = _fake_run(tmp_path / "run", RunSettings(seed=1))
    (run / "extra").mkdir()  # a folder inside: not something a run writes
    for out in (mine, run, tmp_path / "afile"):
        if out.name == "afile":
            out.write_text("x")
        assert main(["run", "--out", str(out), "--force"]) == 2
        assert "--force replaces only a run folder" in _err_line(capsys)
    assert (mine / "notes.txt").read_text() == "mine" and (run / "extra").is_dir()
    (run / "extra").rmdir()
    assert runfolder.is_run_folder(run)
    new = tmp_path / ".new"
    new.mkdir()
    (new / "settings.json").write_text("{}")
    runfolder.replace_folder(new, run, force=True)
    assert _names(run) == ["settings.json"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile", "mine", "run"]


def test_run_resume_does_nothing_for_the_same_run_and_refuses_another(tmp_path, capsys,
                                                                      monkeypatch):
    monkeypatch.setattr(cellrun, "run_cell", lambda *a, **k: pytest.fail("should not run"))
    out = _fake_run(tmp_path / "r", RunSettings(seed=3, n_knots=43))
    assert main(["run", "--out", str(out), "--resume", "--seed", "3", "--n", "43"]) == 0
    assert "nothing to do" in capsys.readouterr().out
    assert main(["run", "--out", str(out), "--resume", "--seed", "4", "--n", "43"]) == 2
    assert "other settings (seed 3 there, 4 now)" in _err_line(capsys)
    (out / "knots.csv").unlink()
    assert main(["run", "--out", str(out), "--resume", "--seed", "3", "--n", "43"]) == 2
    assert "incomplete: knots.csv is missing" in _err_line(capsys)
    assert main(["run", "--out", str(tmp_path), "--resume"]) == 2
    assert "not a run folder" in _err_line(capsys)


def test_sole_force_in_another_format_leaves_one_mesh(tmp_path, capsys):
    out = tmp_path / "s"
    assert main(["sole", "-o", str(out)]) == 0
    assert main(["sole", "-o", str(out), "--force", "--format", "ply"]) == 0
    names = _names(out)
    assert "sole.ply" in names and "sole.stl" not in names, names


# -- 2. resources: estimated before the work, refused above a documented limit -----------------
@pytest.mark.parametrize("argv, said", [
    (["--rate", "1e9"], r"--rate: a 2\.\d+ s trajectory at 1e\+09 Hz is 2\.\d+e\+09 samples "
                        r"\(~\d+ GB\); at most 1e\+07 \(cell.limits.MAX_SAMPLES\)"),
    (["--rate", "1e8"], r"--rate: .* 2\.\d+e\+08 samples"),
    (["--v-max", "1e-300"], r"--v-max: the plan would take at least 4e\+302 s for a 400 mm path"),
    (["--a-max", "1e-300"], r"--a-max: the plan would take at least 4e\+151 s .*at most 86400 s"),
])
def test_plans_too_large_to_make_are_refused_with_the_estimate(tmp_path, capsys, argv, said):
    knots = _knots_csv(tmp_path / "k.csv", SQUARE)
    out = tmp_path / "t.csv"
    assert main(["plan", str(knots), "-o", str(out), "--closed", "paper", *argv]) == 2
    assert re.search(said, _err_line(capsys))
    assert not out.exists()


def test_coordinates_beyond_a_cell_are_refused(tmp_path, capsys):
    knots = _knots_csv(tmp_path / "k.csv", np.array(SQUARE) * 1e10)
    assert main(["plan", str(knots), "-o", str(tmp_path / "t.csv"), "--closed", "paper"]) == 2
    assert "knot 1 has a coordinate of 1e+12 mm, beyond +-1e+06 mm" in _err_line(capsys)


def test_plans_of_many_knots_are_sized_by_their_law():
    from cell.planner import plan

    t = np.linspace(0, 2 * np.pi, 60_000, endpoint=False)
    ellipse = np.column_stack([100 * np.cos(t), 50 * np.sin(t), 0 * t])
    with pytest.raises(KnotError, match=r"60000 knots: planning them \(time-optimal\) would hold "
                                        r"~600 MB .* take at most 50000 knots"):
        plan(ellipse, v_max=1000, a_max=2000, timing="time-optimal", closed="periodic")


def test_absurd_plans_warn_in_one_line_with_why():
    from cell.planner import plan

    t = np.linspace(0, 2 * np.pi, 20_000, endpoint=False)
    ellipse = np.round(np.column_stack([100 * np.cos(t), 50 * np.sin(t), 0 * t]), 6)
    with pytest.warns(CellWarning, match=r"the plan takes 1\d\d\.\d s for a 484.4 mm path .*"
                                         r"uniform-scale runs the whole path at the pace of its "
                                         r"hardest point"):
        plan(ellipse, v_max=1000, a_max=2000, closed="paper")
    # a 620 mm loop out and back: 3974 s before the joint-limit law of issue 11 re-gridded the
    # phase plane, 1.66 s now, and a plan that is not absurd does not warn
    line = [[0, 0, 0], [155, 0, 0], [310, 0, 0]]
    with warnings.catch_warnings():
        warnings.simplefilter("error", CellWarning)
        traj = plan(line, v_max=1000, a_max=2000, timing="time-optimal", closed="periodic")
    assert traj.duration < 2.0


def test_a_soles_plans_do_not_warn(coarse_cloud):
    """The absurd-plan warning must not fire on the cell's own work: a sole's glue path with
    every law and loop mode (these take 1.2-9x a straight line's time; the bar is 20x)."""
    from cell.planner import plan

    _, sole = coarse_cloud
    knots = sole.glue_path[:: len(sole.glue_path) // 85][:85]
    with warnings.catch_warnings():
        warnings.simplefilter("error", CellWarning)
        for closed, timing in (("paper", "uniform-scale"), ("periodic", "time-optimal"),
                               ("periodic", "constant-speed"), ("open", "uniform-scale")):
            for v, a in ((1000, 2000), (100, 100), (500, 20000)):
                plan(knots, beta=0.5, v_max=v, a_max=a, timing=timing, closed=closed,
                     speed=v / 2 if timing == "constant-speed" else None)


def test_scan_grids_are_estimated_before_a_ray_is_cast(tmp_path, capsys):
    for argv, flag in ((["--spacing", "0.01"], "--spacing"), (["--rate", "1e6"], "--rate"),
                       (["--speed", "0.001"], "--speed")):
        assert main(["scan", "-o", str(tmp_path / "c.ply"), *argv]) == 2
        line = _err_line(capsys)
        assert line.startswith(f"solecell scan: error: {flag}: the scan would cast ") and \
            "at most 2e+07 (cell.limits.MAX_SCAN_RAYS)" in line, line
    assert _names(tmp_path) == []


@pytest.mark.parametrize("argv, said", [
    (["--flow", "1e6"], "--flow: glue flow of 1e+06 mm^3/s (speed-synchronised)"),
    (["--a-max", "0.001", "--speed", "5"], "--a-max: the cycle would take at least"),
    (["--speed", "1"], "--speed: speed_mm_s must be in [5, 500], got 1"),
    (["--rate", "1e6"], "--rate: rate_hz must be in [10, 10000]"),
    (["--n", "5000"], "--n: 5000 knots asked for, but a 290 x 104 mm part's glue path holds at "
                      "most ~2366 points"),
])
def test_a_run_too_large_is_refused_before_its_first_stage(tmp_path, capsys, monkeypatch, argv,
                                                           said):
    monkeypatch.setattr(cellrun, "simulate", lambda *a, **k: pytest.fail("a stage ran"))
    assert main(["run", "--out", str(tmp_path / "r"), *argv]) == 2
    line = _err_line(capsys)
    assert line.startswith(f"solecell run: error: {said}"), line
    assert _names(tmp_path) == []


# -- 3. every setting validated before the first stage ------------------------------------------
def _leaves(d, path=()):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from _leaves(v, (*path, k))
        else:
            yield (*path, k), v


def _with(d, path, value):
    d = json.loads(json.dumps(d))
    node = d
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    return d


def test_wrong_json_types_anywhere_in_a_config_are_input_errors():
    """Every leaf of every nested settings class, given the wrong JSON type, is refused with an
    InputError (before: TypeError/ValueError tracebacks, or silently accepted: a 2-element
    base position, ``random_sole: "no"``, a string in ``bumps``)."""
    base = json.loads(json.dumps(RunSettings().to_dict(), default=list))
    for path, default in _leaves(base):
        if path[-1] == "window_mm":  # an optional (lo, hi)
            wrong = [1.5, {}, "", [1.0], [2.0, 1.0], [[1.0, 2.0]]]
        elif default is None:  # a path or an optional array
            wrong = [1.5, {}, [[1.0]]] if path[-1].endswith("rad") or "limit" in path[-1] \
                else [1, [1, 2], {}, ""]
        elif isinstance(default, bool):
            wrong = [None, 1, 0.0, "no", [True]]
        elif isinstance(default, (int, float)):
            wrong = [None, True, "1", [1, 2], {}]
        elif isinstance(default, str):
            wrong = [None, 1, [default], {}]
        else:  # a list: a vector, or bumps
            wrong = [None, "x", {}, 1.0] + ([default[:-1]] if default else [[[0.5]]])
        for value in wrong:
            with pytest.raises(InputError):
                RunSettings.from_dict(_with(base, path, value))
    for bad in ([1, 2], None, "x", 3):
        with pytest.raises(InputError):
            RunSettings.from_dict(_with(base, ("sole", "bumps"), [bad]))
    for bad in ([1], [1, -2], None, "x", 3):  # a stop is a (start_s, dwell_s >= 0) pair
        with pytest.raises(InputError):
            RunSettings.from_dict(_with(base, ("conveyor", "stops"), [bad]))


def test_a_partial_config_keeps_the_runs_own_defaults():
    s = RunSettings.from_dict({"glue": {"flow_mm3_s": 200.0}, "sole": {"size_eu": 40.0}})
    assert (s.glue.flow_mode, s.glue.ray_interval_steps, s.glue.flow_mm3_s) == \
        ("speed-synchronised", 2, 200.0)
    assert (s.sole.side, s.sole.size_eu) == ("left", 40.0)


def test_a_bad_config_writes_nothing_and_runs_no_stage(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(cellrun, "simulate", lambda *a, **k: pytest.fail("a stage ran"))
    for doc, said in (([1, 2], "expected a JSON object"),
                      ({"settings": {"layout": {"base_position_mm": [1, 2]}}},
                       "Expected layout.base_position_mm of shape (3,), got (2,)"),
                      ({"settings": {"sole": {"bumps": [[0.5, 0, "a", 5]]}}},
                       "SoleSpec.bumps[0] must be a number, got 'a'"),
                      ({"settings": {"random_sole": "no"}}, "random_sole must be true or false"),
                      ({"settings": {"beta": None}}, "beta must be a number, got None")):
        (tmp_path / "c.json").write_text(json.dumps(doc))
        assert main(["run", "--config", str(tmp_path / "c.json"), "--out",
                     str(tmp_path / "r")]) == 2
        assert said in _err_line(capsys)
    assert _names(tmp_path) == ["c.json"]


def test_mesh_errors_are_settings_errors(tmp_path, sole_stl):
    good = sole_stl[0].read_bytes()
    (tmp_path / "cut.stl").write_bytes(good[:3000])
    (tmp_path / "text.stl").write_text("not a mesh at all, just words in a file")
    (tmp_path / "empty.stl").write_bytes(b"")
    (tmp_path / "folder.stl").mkdir()
    (tmp_path / "bad.ply").write_text("hello")
    for name, said in (("cut.stl", r"truncated: 3000 of the \d+ bytes its header promises"),
                       ("text.stl", "truncated"), ("empty.stl", r"empty \(0 bytes\)"),
                       ("folder.stl", "is a folder, not a mesh file"),
                       ("missing.stl", "no such mesh file"), ("bad.ply", "not a PLY file")):
        with pytest.raises(MeshError, match=said):
            RunSettings(mesh=str(tmp_path / name))


# -- 4. silent wrong results: a user mesh is judged against its own geometry --------------------
def test_a_user_meshs_glue_path_comes_from_its_own_top_rim(sole_stl):
    from cell.geometry import hausdorff

    path, truth = sole_stl
    sole = load_sole(path, margin_mm=3.0)
    assert sole.rim_source == "mesh"
    assert hausdorff(sole.rim, truth.rim) < 0.01
    assert hausdorff(sole.glue_path, truth.glue_path) < 0.05
    assert np.sum(sole.glue_normal * truth.glue_normal[
        np.argmin(((sole.glue_path[:, None, :2] - truth.glue_path[None, :, :2]) ** 2).sum(-1),
                  axis=1)], axis=1).min() > 0.95


def test_the_bead_of_a_user_mesh_is_not_judged_against_its_own_knots(sole_stl):
    """Glue laid 20 mm inside the glue path, along knots that sit there too: judged against the
    knots (the old reference) the bead covered everything; against the mesh's own glue path it
    covers nothing, and the report says which reference it used."""
    from cell.conveyor import SolePose
    from cell.dispenser import Deposit
    from cell.geometry import resample_loop

    sole = load_sole(sole_stl[0], margin_mm=3.0)
    off = resample_loop(sole.glue_path + 20.0 * sole.glue_inward, 2000)
    n = len(off)
    deposit = Deposit(off.copy(), off.copy(), np.full(n, 0.1), np.zeros(n), np.zeros(n),
                      np.zeros(n, int), np.empty((0, 3)), np.empty(0, int), n, 0.1)
    report, _, reference = cellrun.stage_bead(RunSettings(), sole, SolePose(), deposit, off)
    assert reference == "glue path from the mesh's top rim (no ground truth given)"
    assert report.coverage < 0.05


def test_parts_that_are_not_soles_are_refused(tmp_path, sole_stl):
    _, truth = sole_stl
    trimesh.creation.icosphere(3, 50.0).export(tmp_path / "sphere.stl")
    trimesh.Trimesh(truth.vertices * [1, -1, -1], truth.faces).export(tmp_path / "flip.stl")
    box = trimesh.creation.box((200.0, 80.0, 20.0))
    trimesh.util.concatenate([box, box.copy().apply_translation((0, 150, 0))]).export(
        tmp_path / "two.stl")
    for name, said in (("sphere.stl", r"only \d% of its underside lies within 2 mm"),
                       ("flip.stl", r"only \d+% of its underside .*\(upside down"),
                       ("two.stl", "2 separate top surfaces")):
        with pytest.raises(MeshError, match=said):
            load_sole(tmp_path / name)
    trimesh.creation.box((100.0, 100.0, 20.0)).export(tmp_path / "square.stl")
    with pytest.warns(CellWarning, match=r"square.stl does not look like a sole: its footprint "
                                         r"is 100 x 100 mm, 1.00 times as long as wide"):
        load_sole(tmp_path / "square.stl")


def test_half_a_cloud_is_refused(coarse_cloud):
    from cell.knots import knots_from_cloud

    cloud, _ = coarse_cloud
    with pytest.raises(ScanError, match=r"the rim runs \d+ mm along the cloud's edge at x = "
                                        r"-?0\.\d mm: the cloud holds only part of the sole"):
        knots_from_cloud(cloud[cloud[:, 0] < 0.0], 43)


def test_a_path_away_from_its_knots_or_under_the_belt_is_refused(tmp_path, capsys):
    from robot_cases import rim_loop, sample_loop

    pts, tan, nrm = rim_loop(n=43)
    t, pos, _ = sample_loop(pts, speed=200.0, accel=2000.0)
    knots = tmp_path / "knots.csv"
    np.savetxt(knots, np.column_stack([pts, tan, nrm]), delimiter=",",
               header="x_mm,y_mm,z_mm,tx,ty,tz,nx,ny,nz", comments="")
    for dz, extra, said in ((-40.0, ["--knots", str(knots)], "goes 15.0 mm below the belt"),
                            (+40.0, ["--knots", str(knots)], "runs up to 40.0 mm from its knots"),
                            (-40.0, [], "goes 15.0 mm below the belt")):
        traj = tmp_path / "t.csv"
        np.savetxt(traj, np.column_stack([t, pos + [0, 0, dz]]), delimiter=",",
                   header="t_s,x_mm,y_mm,z_mm", comments="")
        assert main(["robot", str(traj), "-o", str(tmp_path / "j.csv"), *extra]) == 2
        assert said in _err_line(capsys)
    assert not (tmp_path / "j.csv").exists()


# -- 5. messages that say what is wrong -------------------------------------------------------
def test_an_excel_bom_header_is_read(tmp_path, capsys):
    k = tmp_path / "k.csv"
    k.write_bytes(b"\xef\xbb\xbfx_mm,y_mm,z_mm\n" + b"".join(
        f"{x},{y},{z}\n".encode() for x, y, z in SQUARE))
    assert main(["plan", str(k), "-o", str(tmp_path / "t.csv"), "--closed", "paper"]) == 0
    assert "4 knots" in capsys.readouterr().out


def test_a_folder_is_called_a_folder_and_a_cut_file_truncated(tmp_path, coarse_cloud):
    from cell.io import read_csv, read_point_cloud

    folder = tmp_path / "d.csv"
    folder.mkdir()
    for read in (read_csv, read_point_cloud, RunSettings.from_json):
        with pytest.raises(InputError, match="d.csv is a folder, not a"):
            read(folder)
    cloud, _ = coarse_cloud
    write_point_cloud(tmp_path / "c.ply", cloud[:1000])
    (tmp_path / "cut.ply").write_bytes((tmp_path / "c.ply").read_bytes()[:-100])
    with pytest.raises(InputError, match="cut.ply: the point cloud is truncated: 2\\d{4} of the "
                                         "2\\d{4} bytes its header promises"):
        read_point_cloud(tmp_path / "cut.ply")


def test_a_belt_free_cloud_is_one_sole(coarse_cloud):
    """A cloud cropped to the sole was read as "2 soles": the flat forefoot was taken for the
    belt, cutting heel and toe apart."""
    from cell.knots import knots_from_cloud

    cloud, sole = coarse_cloud
    knots = knots_from_cloud(cloud[cloud[:, 2] > 0.5], 85)
    from cell.geometry import distance_to_loop

    assert distance_to_loop(knots.positions, sole.rim).max() < 1.0


def test_messages_name_options_and_the_first_bad_sample(tmp_path, capsys):
    k = _knots_csv(tmp_path / "k.csv", [[0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 1, 0]])
    assert main(["plan", str(k), "-o", str(tmp_path / "t.csv")]) == 2
    assert _err_line(capsys).endswith("remove it or pass --drop-duplicates")
    t = np.array([0.0, 0.001, 0.0005, 0.003, 0.002, 0.005])  # sample 2 decreases first
    traj = tmp_path / "tr.csv"
    np.savetxt(traj, np.column_stack([t, np.tile([800.0, 0.0, 30.0], (6, 1))]), delimiter=",",
               header="t_s,x_mm,y_mm,z_mm", comments="")
    assert main(["robot", str(traj), "-o", str(tmp_path / "j.csv")]) == 2
    assert "t_s must increase; sample 2 does not (0.0005 after 0.001)" in _err_line(capsys)


# -- 6. the GUI without a display; libraries' own output ----------------------------------------
@pytest.mark.parametrize("display", [None, ":97", "nohost.invalid:0"])
def test_gui_without_a_display_is_one_line_and_leaves_nothing(tmp_path, display):
    env = {k: v for k, v in os.environ.items() if k != "DISPLAY"}
    if display:
        env["DISPLAY"] = display
    proc = subprocess.run([sys.executable, "-m", "cell.cli", "run", "--gui", "--out",
                           str(tmp_path / "r")], capture_output=True, text=True, cwd=ROOT,
                          env={**env, "PYTHONPATH": str(ROOT)}, timeout=120)
    assert proc.returncode == 2 and proc.stdout == ""
    err = proc.stderr.splitlines()
    assert len(err) == 1 and "the PyBullet GUI needs a display" in err[0], proc.stderr
    assert _names(tmp_path) == []


def test_pybullet_warnings_go_to_the_log_not_the_terminal(tmp_path, capfd, caplog):
    import logging

    from cell.world import World

    urdf = tmp_path / "bare.urdf"  # no inertia, no joint axis: PyBullet warns on stdout
    urdf.write_text('<robot name="r"><link name="base"/><link name="l1"><visual><geometry>'
                    '<box size="0.1 0.1 0.1"/></geometry></visual></link><joint name="j1" '
                    'type="revolute"><parent link="base"/><child link="l1"/><limit lower="-1" '
                    'upper="1" effort="1" velocity="1"/></joint></robot>')
    with caplog.at_level(logging.INFO, logger="cell.world"), World() as world:
        world.load_urdf(urdf)
    assert capfd.readouterr() == ("", "")
    assert any("No inertial data for link" in r.getMessage() for r in caplog.records)


def test_commands_print_only_their_own_lines(tmp_path):
    """What reaches fds 1 and 2 of a successful command is its own report: no banner, no
    b3Warning, no open3d or RPly line, no progress bar in a log."""
    sole = tmp_path / "sole"
    for argv, lines in (
            (["sole", "-o", str(sole)], [r"sole EU 42 right: .*"] + [r"wrote .*"] * 5),
            (["scan", "--mesh", str(sole / "sole.stl"), "-o", str(tmp_path / "c.ply"),
              "--spacing", "0.5", "--rate", "250"],
             [r"scanned \d+ profiles: .*", r"wrote .*c\.ply", r"wrote .*c\.json"]),
            (["knots", str(tmp_path / "c.ply"), "-o", str(tmp_path / "k.csv"), "--n", "43"],
             [r".*c\.ply \(\d+ points\): 43 knots, loop \d+\.\d mm, margin 0 mm -> .*"]),
            (["plan", str(tmp_path / "k.csv"), "-o", str(tmp_path / "t.csv"), "--closed",
              "--timing", "constant-speed", "--speed", "100", "--v-max", "500"],
             [r"43 knots, constant-speed, beta=1: duration .*"]),
            (["robot", str(tmp_path / "t.csv"), "--knots", str(tmp_path / "k.csv"), "-o",
              str(tmp_path / "j.csv")],
             [r"TRAJ\.csv in the sole frame; IK at \d+ points along the path; .*",
              r"re-timed within the joint limits: .*", r"joint +max \|qd\| rad/s .*",
              r"\w+ +[\d.]+ +[\d.]+ +[\d.]+ +[\d.]+ +[\d.e+]+", r"execution: .*",
              r"tracking error: .*", r"TCP speed: .*", r"wrote .*j\.csv.*"])):
        proc = _cli(*argv)
        assert proc.returncode == 0 and proc.stderr == "", (argv[0], proc.stderr)
        out = proc.stdout.splitlines()  # every line one of the command's own, each kind seen
        unknown = [o for o in out if not any(re.fullmatch(p, o) for p in lines)]
        unseen = [p for p in lines if not any(re.fullmatch(p, o) for o in out)]
        assert not unknown and set(unseen) <= {r"re-timed within the joint limits: .*"}, \
            (argv[0], unknown, unseen)


@pytest.mark.slow
def test_run_prints_only_its_own_lines_and_judges_a_mesh_by_its_geometry(tmp_path, sole_stl):
    proc = _cli("run", "--mesh", str(sole_stl[0]), "--out", str(tmp_path / "r"))
    assert proc.returncode == 0 and proc.stderr == "", proc.stderr  # no progress bar off a tty
    out = proc.stdout.splitlines()
    assert out[0] == f"solecell run -> {tmp_path / 'r'}" and out[-1].startswith("report: ")
    summary = json.loads((tmp_path / "r" / "summary.json").read_text())
    assert summary["headline"]["bead_reference"] == cellrun.REFERENCES["mesh"]
    assert summary["headline"]["coverage"] > 0.95
    assert "glue path from the mesh's top rim" in (tmp_path / "r" / "report.md").read_text()
    assert runfolder.why_not_resumable(
        tmp_path / "r", RunSettings(mesh=str(sole_stl[0]))) is None
    again = _cli("run", "--mesh", str(sole_stl[0]), "--out", str(tmp_path / "r"), "--resume")
    assert again.returncode == 0 and "nothing to do" in again.stdout


@pytest.mark.slow
@pytest.mark.parametrize("signum, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_real_run_interrupted_mid_stage_leaves_nothing(tmp_path, signum, status):
    import time

    proc = subprocess.Popen([sys.executable, "-m", "cell.cli", "run", "--out", str(tmp_path / "r"),
                             "--no-progress"], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    partial = tmp_path / f".r.partial-{proc.pid}"
    deadline = time.monotonic() + 120
    while not partial.exists() and time.monotonic() < deadline:
        time.sleep(0.1)
    time.sleep(2.0)  # inside a stage
    os.kill(proc.pid, signum)
    out, err = proc.communicate(timeout=60)
    said = "terminated" if signum == signal.SIGTERM else "interrupted"
    assert (proc.returncode, err) == (status, f"solecell run: {said}\n")
    assert _names(tmp_path) == []


@pytest.mark.slow
@pytest.mark.parametrize("signum, status", [(signal.SIGTERM, 143), (signal.SIGINT, 130)])
def test_a_line_interrupted_while_its_worker_glues_leaves_nothing(tmp_path, signum, status):
    """``solecell line`` glues part k in a worker process: interrupted, it used to remove its
    partial folder while the worker went on writing into it (the folder came back), and the
    killed worker's semaphores were reported as "leaked" on the terminal."""
    import time

    proc = subprocess.Popen([sys.executable, "-m", "cell.cli", "line", "--out", str(tmp_path / "L"),
                             "--parts", "2", "--mode", "stop-and-go", "--no-progress"], cwd=ROOT,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONPATH": str(ROOT)},
                            preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    parts = tmp_path / f".L.partial-{proc.pid}" / "parts"
    deadline = time.monotonic() + 120
    while not any(parts.glob("*")) and time.monotonic() < deadline:  # a part is being written
        time.sleep(0.1)
    os.kill(proc.pid, signum)
    _, err = proc.communicate(timeout=60)
    said = "terminated" if signum == signal.SIGTERM else "interrupted"
    assert (proc.returncode, err) == (status, f"solecell line: {said}\n")
    time.sleep(2.0)  # a worker left running would write on
    assert _names(tmp_path) == []
