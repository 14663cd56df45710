"""The line: a stream of soles on one belt through the scanner and the robot station.

Soles ride the belt ``gap_mm`` apart (footprint to footprint). The scanner (world x = 0) scans
each as the belt carries it through; the robot station glues them one after the other:

- ``stop-and-go``: the belt stops each sole centred at the station (decelerating and
  accelerating at the conveyor's ``accel_mm_s2``) and stands until the arm is done with it, so
  the soles behind it stand too; a scan under way pauses and goes on (it stitches by encoder).
- ``tracking``: the belt never stops; the arm glues each sole on the move
  (:mod:`cell.tracking`), starting as soon as the sole is in its window, the plan is ready and
  the arm is free.

Every part is a full cycle of :mod:`cell.cellrun` (a scan through the belt's real motion
profile, perception, plan, IK, execution with glue, bead). The line's time axis (``t`` from 0
when the belt starts, the first sole's front at the laser plane) is built part by part: a part's
scan depends on the stops made for the parts ahead of it, its start on when the arm is free.

The twin itself runs its stages as the cell does: while part k is dispensed (physics), the
perception and planning of part k+1 run in a second worker process (:func:`run_line`, two
processes; threads cannot overlap here: PyBullet and open3d hold the GIL). ``line.json`` has the
measurement (the tasks' wall time against the line's).

Frames: belt frame for the soles' poses, world frame (the conveyor's) for the station and the
window, the sole frame for every bead. Units mm, s.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .cellrun import RunSettings
from .checks import check_choice, check_int, check_number
from .errors import InputError, LimitError, OutputExistsError
from .tracking import MODES, tilt_warning

__all__ = ["LineSettings", "PartTimes", "LineResult", "run_line", "MESH_SUFFIXES"]

logger = logging.getLogger(__name__)

MESH_SUFFIXES = (".stl", ".obj", ".ply")
CLOUD_EVERY = 8
"""A part's run folder keeps every 8th scan point (the full cloud stays in its worker)."""


@dataclass(frozen=True)
class LineSettings:
    """A line run: how many soles, how far apart, which mode, and the cell's settings.

    Attributes:
        parts: number of soles.
        seed: the line's seed (each part's sole, pose, scan noise and glue come from it).
        gap_mm: distance along the belt between one sole's heel and the next one's toe [mm].
        mode: ``stop-and-go`` or ``tracking``.
        meshes: a folder of sole meshes (STL, OBJ, PLY in mm), used in name order and again
            from the first; None: random parametric soles (size, side, shape) from the seed.
        transit_s: the arm's move from the end of one path to the start of the next, in [s]
            (not simulated: the arm is busy for this long).
        plan_s: the time the controller takes for a part's perception and plan, in [s]; None:
            the measured wall time of those stages (the line's figures then vary a little from
            run to run).
        workers: worker processes (2: part k+1 is prepared while part k is dispensed).
        cell: the cell's settings for every part (``conveyor.speed_mm_s`` is the belt speed;
            ``mode``, ``seed``, ``random_sole``, ``random_pose`` and ``mesh`` are set per part).
        max_pose_x_mm, max_pose_y_mm, max_yaw_deg: the random placement of each sole on the
            belt, uniform within these (x adds to the gap).
    """

    parts: int = 5
    seed: int = 0
    # tracking keeps up only if the belt brings a part no faster than the arm glues one: at
    # 100 mm/s a sole of length L [mm] needs ~2.3 L / 100 + 1.2 s (path, lead-in, transit) and
    # comes (L + gap) / 100 s after the last; 500 mm fails for the largest soles (EU 46: a part
    # fell 27 mm out of the window at seed 0), 600 mm leaves room up to EU 48
    gap_mm: float = 600.0
    mode: str = "stop-and-go"
    meshes: str | None = None
    transit_s: float = 1.0
    plan_s: float | None = None
    workers: int = 2
    cell: RunSettings = field(default_factory=RunSettings)
    max_pose_x_mm: float = 10.0
    max_pose_y_mm: float = 30.0
    max_yaw_deg: float = 15.0

    def __post_init__(self):
        check_int(self.parts, "parts", low=1, high=1000)
        check_int(self.seed, "seed", low=0)
        check_number(self.gap_mm, "gap_mm", low=0.0, high=5000.0)
        check_choice(self.mode, "mode", MODES)
        check_number(self.transit_s, "transit_s", low=0.0, high=60.0)
        if self.plan_s is not None:
            check_number(self.plan_s, "plan_s", low=0.0, high=600.0)
        check_int(self.workers, "workers", low=1, high=2)
        check_number(self.max_pose_x_mm, "max_pose_x_mm", low=0.0, high=100.0)
        check_number(self.max_pose_y_mm, "max_pose_y_mm", low=0.0, high=100.0)
        check_number(self.max_yaw_deg, "max_yaw_deg", low=0.0, high=45.0)
        if not isinstance(self.cell, RunSettings):
            raise InputError(f"cell must be RunSettings, got {type(self.cell).__name__}")
        if self.cell.conveyor.stops:
            raise InputError("the line makes the belt's stops itself: cell.conveyor.stops must "
                             "be empty")
        if self.meshes is not None:
            found = mesh_files(self.meshes)
            if not found:
                raise InputError(f"meshes {self.meshes}: no {'/'.join(MESH_SUFFIXES)} file in it")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, d: dict) -> LineSettings:
        """Rebuild settings from :meth:`to_dict` output (unknown keys are an error)."""
        from .cellrun import _from_dict

        return _from_dict(cls, d, "line")


def mesh_files(folder: str | os.PathLike) -> list[Path]:
    """The sole meshes of a folder, in name order."""
    d = Path(folder)
    if not d.is_dir():
        raise InputError(f"meshes {folder}: no such folder")
    return sorted(p for p in d.iterdir() if p.suffix.lower() in MESH_SUFFIXES and p.is_file())


@dataclass(frozen=True)
class PartTimes:
    """One part on the line's time axis, [s] from the belt's start.

    Attributes:
        scan: (start, end) of its pass under the laser.
        plan: (start, end) of its perception and plan (after the scan).
        wait: (start, end) the sole stood at the station (or was in the window) before the arm
            started; empty when the arm was on time.
        glue: (start, end) of the arm's cycle on it (the tracking lead-in included).
        stop: the belt's stop for it ``(start_s, dwell_s)`` (stop-and-go), or None.
    """

    scan: tuple[float, float]
    plan: tuple[float, float]
    wait: tuple[float, float]
    glue: tuple[float, float]
    stop: tuple[float, float] | None


@dataclass(frozen=True, eq=False)
class LineResult:
    """What a line run produced.

    Attributes:
        settings: the line's settings.
        parts: one dict per part (its sole, pose, times and bead figures).
        times: one :class:`PartTimes` per part.
        stops: the belt's stops ``((start_s, dwell_s), ...)``.
        summary: parts per hour, robot utilisation, belt stops, bead figures over the parts.
        out_dir: the line folder; files: {name: path}.
    """

    settings: LineSettings
    parts: list
    times: list
    stops: tuple
    summary: dict
    out_dir: Path | None = None
    files: dict = field(default_factory=dict)


# -- the work of one part, in a worker process ---------------------------------------------------
@dataclass(frozen=True, eq=False)
class _Job:
    k: int
    settings: LineSettings
    run: RunSettings
    front_mm: float          # the sole's toe goes here, belt frame x
    stops: tuple             # the belt's stops so far
    robot_free_s: float      # the arm is done with the part ahead (transit not included)


def _prepare(job: _Job) -> dict:
    """Part k from its sole to its joint trajectory: scan through the belt's motion so far,
    perception, plan, schedule at the station, IK. Returns what execution needs."""
    from .cellrun import (
        _scene_of,
        _Stages,
        stage_ik,
        stage_ik_tracking,
        stage_knots,
        stage_plan,
        stage_sole,
    )
    from .conveyor import Conveyor, SolePose
    from .scanner import scan_body
    from .world import World

    wall0 = time.perf_counter()
    ls, run = job.settings, job.run
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(run.seed).spawn(5)]
    rng_sole, rng_pose, rng_scan, _, rng_belt = rngs
    stage = _Stages(False)
    with stage("sole"):
        sole, _ = stage_sole(run, rng_sole, rng_pose)
        pose = SolePose.random(rng_pose, max_x_mm=ls.max_pose_x_mm, max_y_mm=ls.max_pose_y_mm,
                               max_yaw_deg=ls.max_yaw_deg)
        # toe at the front (plus the random x, which adds to the gap)
        foot = pose.to_belt(sole.vertices)[:, 0] - pose.x_mm
        pose = dataclasses.replace(pose, x_mm=job.front_mm - foot.max() - abs(pose.x_mm))
        back_mm = pose.x_mm + foot.min()
    belt_cfg = dataclasses.replace(run.conveyor, stops=job.stops)
    e0 = -(pose.x_mm + foot.max() + run.scanner.margin_mm)  # scan_body's first profile
    t_scan0 = belt_cfg.time_at(e0)
    with World() as world:
        with stage("scan"):
            belt = Conveyor(world, belt_cfg.shifted(t_scan0))
            body = belt.place(sole, pose)
            scan = scan_body(belt, body, scanner=run.scanner, rng=rng_scan)
            scan = _encoder_gated(scan)
            t_scan1 = belt_cfg.time_at(-(back_mm - run.scanner.margin_mm))
        with stage("knots"):
            knots = stage_knots(run, scan.points_belt, (run.n_knots,))[run.n_knots]
        with stage("plan"):
            enc_st = run.layout.station_x_mm - pose.x_mm
            belt.move_to(enc_st)
            knots_world = dataclasses.replace(knots, positions=belt.belt_to_world(knots.positions))
            traj = stage_plan(run, knots_world.positions)
        plan_s = ls.plan_s if ls.plan_s is not None else stage.timings["knots"] + stage.timings["plan"]
        ready = t_scan1 + plan_s
        arm_ready = job.robot_free_s + (ls.transit_s if job.k > 0 else 0.0)
        v, motion, stop, tracked = run.conveyor.speed_mm_s, None, None, None
        with stage("ik"):
            if run.mode == "stop-and-go":
                t_dec = belt_cfg.time_at(enc_st - 0.5 * belt_cfg.stop_loss_mm)
                arrive = t_dec + belt_cfg.ramp_s
                start = max(arrive, ready, arm_ready)
                arm, traj, jt, *_ = stage_ik(world, run, traj, knots_world,
                                             *_scene_of(belt, body, sole, pose))
                stop = (t_dec, start - arrive + jt.duration)
                wait = (arrive, start)
            else:
                from .tracking import check_not_retimed, plan_tracking

                start, e_start, wait = _tracking_start(run, traj, enc_st, belt_cfg, ready,
                                                       arm_ready, ls.transit_s)
                cyc = plan_tracking(run, traj, enc_st, knots_world, rng=rng_belt,
                                    start_encoder_mm=e_start)
                arm, jt, *_ = stage_ik_tracking(world, cyc.settings, traj, cyc.trajectory,
                                                cyc.knots, *_scene_of(belt, body, sole, pose))
                check_not_retimed(jt)
                motion, tracked = cyc.motion, cyc.summary()
    times = PartTimes((t_scan0, t_scan1), (t_scan1, ready), wait, (start, start + jt.duration),
                      stop)
    keep = slice(None, None, CLOUD_EVERY)
    small = dataclasses.replace(scan, points_belt=scan.points_belt[keep],
                                points_sole=scan.points_sole[keep], profile=scan.profile[keep],
                                on_sole=scan.on_sole[keep])
    return {"k": job.k, "run": run, "sole": sole, "pose": pose, "scan": small, "knots": knots,
            "traj": traj, "joints": jt, "motion": motion, "tracking": tracked, "times": times,
            "back_mm": back_mm, "speed": v, "timings": dict(stage.timings), "plan_s": plan_s,
            "wall_s": time.perf_counter() - wall0}


def _encoder_gated(scan):
    """Profiles as an encoder-triggered profiler gives them: one per half line spacing of
    travel, none while the belt stands (a time-triggered sensor repeats the same line)."""
    enc = scan.profile_encoder_mm
    keep = np.zeros(len(enc), bool)
    last = -np.inf
    step = 0.5 * scan.line_spacing_mm
    for i, e in enumerate(enc.tolist()):  # a few thousand profiles
        if e - last >= step:
            keep[i], last = True, e
    if keep.all():
        return scan
    pts = keep[scan.profile]
    return dataclasses.replace(scan, points_belt=scan.points_belt[pts],
                               points_sole=scan.points_sole[pts], profile=scan.profile[pts],
                               on_sole=scan.on_sole[pts])


def _tracking_start(run, traj, enc_st, belt_cfg, ready, arm_ready, transit_s):
    """When part k's tracked cycle starts: as soon as its sole is far enough into the window,
    its plan is ready and the arm is free; (start_s, encoder then, wait (from, to))."""
    from .tracking import path_span_mm, schedule, sweep

    v = run.conveyor.speed_mm_s
    t, path_x, window = sweep(run, traj, enc_st)
    a, b = path_span_mm(path_x, t, v)
    # on time, a part starts with its sweep centred on the station (as a single tracked cycle:
    # at the window's edges the arm is near its singular postures); late, as late as the window
    # allows. Throughput is the belt's either way.
    e_c = schedule(path_x, t, v, window, centre_mm=run.layout.station_x_mm)  # raises if too fast
    t_c, t_hi = belt_cfg.time_at(e_c), belt_cfg.time_at(window[1] - b)
    start = max(t_c, ready, arm_ready)
    if start > t_hi + 1e-9:
        short = (start - t_hi) * v
        need = (t[-1] + transit_s) * v  # the belt's travel per part must cover the arm's time
        raise LimitError(f"the sole leaves the tracking window {short:.0f} mm before the arm "
                         f"can start on it: the arm needs {t[-1] + transit_s:.1f} s a part "
                         f"(cycle and transit), {need:.0f} mm of belt at {v:g} mm/s from one "
                         f"sole's toe to the next; widen the gap or run the belt slower",
                         "gap_mm", short)
    return start, float(belt_cfg.travel_mm(np.array([0.0, start]))[-1]), (t_c, start)


def _execute(prep: dict, part_dir: str) -> dict:
    """Part k's execution with glue, its bead, and its run folder (bead report, replay)."""
    from .cellrun import (
        CellResult,
        _headline,
        _Stages,
        plan_summary,
        stage_bead,
        stage_execute,
        write_run,
    )
    from .conveyor import Conveyor
    from .station import load_profile
    from .world import World

    wall0 = time.perf_counter()
    run, sole, pose, jt, motion = prep["run"], prep["sole"], prep["pose"], prep["joints"], prep["motion"]
    rng_glue = np.random.default_rng(np.random.SeedSequence(run.seed).spawn(5)[3])
    stage = _Stages(False)
    with World() as world:
        belt = Conveyor(world, run.conveyor)
        body = belt.place(sole, pose)
        belt.move_to(run.layout.station_x_mm - pose.x_mm)
        arm = load_profile(world, run.robot, run.layout)
        for other in (body, belt.body):
            world.disable_collisions(arm.body, other)
        traj = prep["traj"]
        with stage("execute"):
            if motion is not None:
                from .tracking import execute_tracking

                log, deposit = execute_tracking(world, run, arm, jt, traj.arc_length(), belt,
                                                motion, [body], rng_glue)
            else:
                log, deposit, _ = stage_execute(world, run, arm, jt, traj.arc_length(), [body],
                                             rng_glue)
        with stage("bead"):
            report, path_sole, reference = stage_bead(run, sole, pose, deposit,
                                                      prep["knots"].positions)
        st = {"sole": {"extent_mm": sole.extent_mm.tolist(), "pose": dataclasses.asdict(pose),
                       "source": sole.source},
              "knots": {"n": run.n_knots}, "scan": {"points_kept": int(len(prep["scan"].points_belt)),
                                                    "every": CLOUD_EVERY},
              "plan": plan_summary(traj),
              "ik": {"duration_s": jt.duration, "joints": jt.motion_summary()},
              "execute": {k: v for k, v in log.summary().items() if k != "real_time_factor"},
              "bead": {"reference": reference, **report.to_dict()}}
        st["bead"].pop("model", None)
        offset_abs = float(np.abs(report.offset_mm[report.covered]).mean()) if report.covered.any() else 0.0
        warnings = []
        if jt.slowed:
            warnings.append(f"re-timed: the joints' velocity limits slowed the plan by "
                            f"{jt.slowdown:.3f}x")
        if motion is not None:
            st["tracking"] = {**prep["tracking"], "offset_abs_mean_mm": offset_abs}
            if st["tracking"]["tilt_limited_knots"]:
                warnings.append(tilt_warning(st["tracking"]))
        res = CellResult(run, sole, pose, prep["scan"], prep["knots"], {run.n_knots: prep["knots"]},
                         traj, jt, log, deposit, report, reference, path_sole, arm, body,
                         np.stack([belt.belt_lo, belt.belt_hi]), st, _headline(st), tuple(warnings),
                         {**prep["timings"], **stage.timings}, belt_motion=motion)
        out = Path(part_dir)
        out.mkdir(parents=True)
        write_run(res, out, world=world)
    return {"k": prep["k"], "summary": {**res.summary, "offset_abs_mean_mm": offset_abs},
            "warnings": list(warnings), "timings": res.timings_s,
            "wall_s": time.perf_counter() - wall0}


def _part_run(settings: LineSettings, k: int, meshes: list[Path]) -> RunSettings:
    seed = int(np.random.SeedSequence(settings.seed, spawn_key=(k,)).generate_state(1)[0] >> 1)
    mesh = str(meshes[k % len(meshes)]) if meshes else None
    return dataclasses.replace(settings.cell, seed=seed, mode=settings.mode, mesh=mesh,
                               random_sole=mesh is None, random_pose=False)


def run_line(settings: LineSettings, out_dir: str | os.PathLike, *, progress: bool = False
             ) -> LineResult:
    """Send ``settings.parts`` soles down the line and write the line folder.

    The folder (built as a hidden sibling, renamed when complete) holds ``line.json`` (settings,
    every part's times and bead figures, the line's figures, the pipelining measurement),
    ``timeline.png`` (a Gantt chart: scan, plan, wait, glue per part, and the belt's stops) and
    ``parts/part-NN/``, a run folder per part (bead report, figures, replay.html; its scan cloud
    keeps every 8th point).

    Raises:
        OutputExistsError: ``out_dir`` exists.
        LimitError: the belt is too fast for the tracking window, or the soles too close for
            the arm to keep up in tracking mode (``name``, ``value`` say by how much).
        CellError: a part's cycle failed (``exc.part`` is its index); nothing is left.
    """
    import shutil
    from concurrent.futures import ProcessPoolExecutor
    from multiprocessing import get_context

    from tqdm import tqdm

    from .backends import _terminate

    if not isinstance(settings, LineSettings):
        raise InputError(f"settings must be LineSettings, got {type(settings).__name__}")
    out = Path(out_dir)
    from .runfolder import clean_stale

    clean_stale(out)  # what a line killed outright left beside out
    if out.exists() or out.is_symlink():
        raise OutputExistsError(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    (tmp / "parts").mkdir(parents=True)
    meshes = mesh_files(settings.meshes) if settings.meshes else []
    wall0 = time.perf_counter()
    preps: list[dict] = []
    execs: list[Any] = []
    stops: list[tuple[float, float]] = []
    # the dataset's workers: Ctrl-C left to this process, a clean exit on SIGTERM (no "leaked
    # semaphore" lines), gone with it if it is killed
    pool = ProcessPoolExecutor(settings.workers, mp_context=get_context("spawn"),
                               initializer=_line_worker, initargs=(os.getpid(),)) \
        if settings.workers > 1 else None
    bar = tqdm(total=2 * settings.parts, desc="line", unit="task", disable=not progress)
    try:
        front, free = 0.0, 0.0
        for k in range(settings.parts):
            job = _Job(k, settings, _part_run(settings, k, meshes), front, tuple(stops), free)
            try:
                prep = _prepare(job) if pool is None else pool.submit(_prepare, job).result()
            except Exception as exc:
                _tag(exc, k)
                raise
            bar.update()
            preps.append(prep)
            times = prep["times"]
            if times.stop is not None:
                stops.append(times.stop)
            front, free = prep["back_mm"] - settings.gap_mm, times.glue[1]
            part_dir = str(tmp / "parts" / f"part-{k:02d}")
            # part k is dispensed while the loop goes on to prepare part k+1
            execs.append(_execute(prep, part_dir) if pool is None else
                         pool.submit(_execute, prep, part_dir))
        results = []
        for k, e in enumerate(execs):
            try:
                results.append(e if pool is None else e.result())
            except Exception as exc:
                _tag(exc, k)
                raise
            bar.update()
        wall = time.perf_counter() - wall0
        res = _result(settings, preps, results, tuple(stops), wall)
        files = {"line": _write_json(tmp / "line.json", res),
                 "timeline": _plot_timeline(res, tmp / "timeline.png")}
        if out.exists() or out.is_symlink():
            raise OutputExistsError(out)
        tmp.rename(out)
    except BaseException:
        if pool is not None:  # a worker still writing its part into tmp would bring tmp back
            _terminate(pool)
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    finally:
        bar.close()
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return dataclasses.replace(res, out_dir=out, files={k: out / p.name for k, p in files.items()})


def _line_worker(parent_pid: int) -> None:
    """A line worker's set-up: the dataset's (:func:`cell.backends._worker_init`), and tqdm's
    lock a thread lock, not a semaphore: a worker busy in a long C call when the line is
    interrupted is killed after 5 s, and the semaphore it held was reported "leaked"."""
    import threading

    from tqdm import tqdm

    from .backends import _worker_init

    tqdm.set_lock(threading.RLock())
    _worker_init(parent_pid)


def _tag(exc: BaseException, k: int) -> None:
    if hasattr(exc, "args") and not hasattr(exc, "part"):
        try:
            exc.part = k  # type: ignore[attr-defined]
        except AttributeError:
            return
        if exc.args and isinstance(exc.args[0], str):
            exc.args = (f"part {k}: {exc.args[0]}", *exc.args[1:])


def _result(settings: LineSettings, preps, results, stops, wall_s: float) -> LineResult:
    times = [p["times"] for p in preps]
    parts = []
    for p, r in zip(preps, results, strict=True):
        t = p["times"]
        spec = p["sole"].spec
        parts.append({"part": p["k"], "seed": p["run"].seed, "source": p["sole"].source,
                      "size_eu": spec.size_eu if spec else None, "side": spec.side if spec else None,
                      "pose": dataclasses.asdict(p["pose"]),
                      "scan_s": list(t.scan), "plan_s": list(t.plan), "wait_s": list(t.wait),
                      "glue_s": list(t.glue), "stop": list(t.stop) if t.stop else None,
                      "folder": f"parts/part-{p['k']:02d}", **r["summary"],
                      "slowdown": p["joints"].slowdown, "warnings": r["warnings"]})
    glue = np.array([t.glue for t in times])
    n = len(times)
    # steady state: parts leave the station one cycle apart; one part: its own cycle
    pitch = (glue[-1, 1] - glue[0, 1]) / (n - 1) if n > 1 else glue[0, 1] - glue[0, 0]
    busy = float((glue[:, 1] - glue[:, 0]).sum())
    span = float(glue[-1, 1] - glue[0, 0])
    task_s = sum(p["wall_s"] for p in preps) + sum(r["wall_s"] for r in results)

    def stat(key, f):
        vals = [r["summary"][key] for r in results if r["summary"].get(key) is not None]
        return float(f(vals)) if vals else None

    summary = {
        "mode": settings.mode, "parts": n, "belt_speed_mm_s": settings.cell.conveyor.speed_mm_s,
        "gap_mm": settings.gap_mm, "parts_per_hour": 3600.0 / pitch,
        "cycle_s": pitch, "makespan_s": float(glue[-1, 1]),
        "robot_utilisation": busy / span if span > 0 else 1.0,
        "belt_stops": len(stops), "belt_stopped_s": float(sum(d + settings.cell.conveyor.ramp_s
                                                              for _, d in stops)),
        "coverage_min": stat("coverage", min), "coverage_mean": stat("coverage", np.mean),
        "offset_abs_mean_mm": stat("offset_abs_mean_mm", np.mean),
        "offset_mean_mm": stat("offset_mean_mm", np.mean),
        "width_std_mm": stat("width_std_mm", np.mean),
        "wall_s": wall_s, "task_wall_s": task_s, "workers": settings.workers,
        "pipelining_speedup": task_s / wall_s,
    }
    return LineResult(settings, parts, times, stops, summary)


def _write_json(path: Path, res: LineResult) -> Path:
    from .io import write_json

    return write_json(path, {"frame": "belt (poses), world (station), sole (beads)",
                             "units": "mm, s", "settings": res.settings.to_dict(),
                             "summary": res.summary, "stops": [list(s) for s in res.stops],
                             "parts": res.parts})


def _plot_timeline(res: LineResult, path: Path) -> Path:
    from .plots import figure, save_figure

    n = len(res.times)
    fig, ax = figure(figsize=(11, 1.2 + 0.55 * n))
    colours = {"scan": "#3fa9d6", "plan": "#f2a93b", "wait": "#bbbbbb", "glue": "#d62d9a"}
    for k, t in enumerate(res.times):
        for name in ("scan", "plan", "wait", "glue"):
            a, b = getattr(t, name)
            if b > a:
                ax.barh(k, b - a, left=a, height=0.6, color=colours[name],
                        label=name if k == 0 or name == "wait" else None)
    ramp = res.settings.cell.conveyor.ramp_s
    for i, (a, d) in enumerate(res.stops):
        ax.axvspan(a, a + d + 2 * ramp, color="k", alpha=0.08, label="belt stopped" if i == 0 else None)
    handles, labels = ax.get_legend_handles_labels()
    uniq = dict(zip(labels, handles, strict=True))
    ax.legend(uniq.values(), uniq.keys(), fontsize=8, loc="lower right", ncol=5)
    s = res.summary
    ax.set(yticks=range(n), yticklabels=[f"part {k}" for k in range(n)], xlabel="line time [s]",
           title=f"{s['mode']}, belt {s['belt_speed_mm_s']:g} mm/s, gap {s['gap_mm']:g} mm: "
                 f"{s['parts_per_hour']:.0f} parts/h, robot {100 * s['robot_utilisation']:.0f} % busy")
    ax.invert_yaxis()
    return save_figure(fig, path)
