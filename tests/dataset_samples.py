"""Light sample functions for the dataset engine's tests and benchmark (``cell.dataset``).

Each is a top-level function ``fn(index, seed, work_dir, **settings) -> dict`` that draws only
from ``numpy.random.default_rng(seed)``. Worker processes import this module by name, so the
tests folder must be on their path (pytest's sys.path reaches spawned workers; Ray workers and
subprocesses get it through PYTHONPATH).
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np

from cell.io import write_points_csv
from cell.planner import plan
from cell.plots import figure, save_figure


def planner_sample(index: int, seed: int, work_dir: Path, *, n_knots: int = 12,
                   rate_hz: float = 100.0, timing: str = "uniform-scale") -> dict:
    """A closed trajectory planned through random star-shaped knots: knots and trajectory CSV,
    top-view PNG; fields: knot count, duration [s], length [mm]; timings per stage."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    angle = np.sort(rng.uniform(0, 2 * np.pi, n_knots))
    radius = rng.uniform(40.0, 120.0, n_knots)
    knots = np.column_stack([radius * np.cos(angle), radius * np.sin(angle), rng.uniform(0, 10, n_knots)])
    t1 = time.perf_counter()
    traj = plan(knots, beta=1.0, v_max=200.0, a_max=2000.0, closed="paper", timing=timing)
    t2 = time.perf_counter()
    write_points_csv(work_dir / "knots.csv", knots)
    traj.to_csv(work_dir / "trajectory.csv", rate_hz)
    _, p, _, _ = traj.sample_rate(rate_hz)
    fig, ax = figure(figsize=(2, 2))
    ax.plot(p[:, 0], p[:, 1], lw=0.8)
    ax.plot(knots[:, 0], knots[:, 1], "o", ms=2)
    ax.set_aspect("equal")
    save_figure(fig, work_dir / "top.png", dpi=40)
    t3 = time.perf_counter()
    return {"n_knots": n_knots, "duration_s": traj.duration, "length_mm": traj.arc_length(),
            "timings_s": {"knots": t1 - t0, "plan": t2 - t1, "write": t3 - t2}}


def flaky_sample(index: int, seed: int, work_dir: Path, *, fail: list[int] = (),
                 marker: str | None = None) -> dict:
    """Writes ``value.txt``; raises for indices in ``fail`` while the file ``marker`` exists
    (always, if no marker is given) after writing part of its output."""
    (work_dir / "value.txt").write_text(f"{np.random.default_rng(seed).random():.17g}\n")
    if index in fail and (marker is None or os.path.exists(marker)):
        raise ValueError(f"bad sample {index}")
    return {"value_file": "value.txt"}


def slow_sample(index: int, seed: int, work_dir: Path, *, delay_s: float = 0.3,
                crash: list[int] = ()) -> dict:
    """Sleeps ``delay_s`` then writes ``data.bin`` (64 random bytes) in a sub-folder; the worker
    process exits abruptly (as a segfault would) for indices in ``crash``."""
    if index in crash:
        os._exit(3)
    time.sleep(delay_s)
    (work_dir / "sub").mkdir()
    (work_dir / "sub" / "data.bin").write_bytes(np.random.default_rng(seed).bytes(64))
    return {"delay_s": delay_s}


def bad_fields_sample(index: int, seed: int, work_dir: Path) -> dict:
    """Returns a NaN field (never allowed in a manifest)."""
    return {"score": float("nan")}
