"""The paper's simulation results regenerated (§3, Tables 1-3, Fig. 6-14).

:func:`paper_simulation` writes one folder: the Table 1 knots, paths / speeds / accelerations
for beta = 0, 0.5, 1 on both tasks, the cubic-spline comparison with its overshoot, Table 2
(planning time measured here beside the paper's MATLAB figures), Table 3 (the three limit
cases beside what the paper reports), the figures, ``settings.json`` and ``summary.md``.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .baselines import cubic_spline, overshoot
from .errors import OutputExistsError
from .io import write_json, write_points_csv
from .planner import plan

__all__ = ["PAPER_TASKS", "PAPER_TABLE2_MS", "PAPER_TABLE3", "Table3Row", "table3",
           "PaperResults", "paper_simulation"]

logger = logging.getLogger(__name__)

PAPER_TASKS = {
    "task1": np.array([(0, 0, 0), (100, 0, 0), (100, 100, 0), (200, 100, 0), (200, 0, 0)], float),
    "task2": np.array([(0, 0, 0), (100, 0, 0), (100, 200, 0), (400, 200, 0), (400, 0, 0)], float),
}
"""Table 1: knot positions (x, y, z) in mm."""

PAPER_TABLE2_MS = {"task1": {"catmull_rom": (20.7, 2.8), "cubic": (26.6, 4.1)},
                   "task2": {"catmull_rom": (21.8, 2.7), "cubic": (27.1, 3.9)}}
"""Table 2: planning time in ms (mean, std over 20 runs), MATLAB, i7 4 GHz."""

PAPER_TABLE3 = [  # (v_r,max mm/s, a_r,max mm/s^2, what the paper reports)
    (1000.0, 2000.0, "max speed below 300 mm/s; max acceleration 2000 mm/s^2 (at t = 0), "
                     "equal to the limit"),
    (1000.0, 3000.0, "max acceleration 3000 mm/s^2; motion time about 0.7 s shorter than case 1"),
    (300.0, 3000.0, "max speed equals 300 mm/s; max acceleration below 3000 mm/s^2"),
]
"""Table 3: the three limit cases (task #2, beta = 0) and the paper's account of Fig. 13-14."""


@dataclass(frozen=True)
class Table3Row:
    """One limit case of Table 3 as planned here (task #2, beta = 0, uniform-scale).

    Attributes:
        case: 1, 2 or 3.
        v_limit / a_limit: the robot's limits [mm/s], [mm/s^2].
        max_speed / max_acceleration: exact maxima of the planned trajectory.
        motion_time: duration [s].
        t_max_acceleration: when the acceleration peaks [s].
        binding: which limit is reached ("speed" or "acceleration").
        printed_eq10_max_acceleration: what Eq. 10 as printed would give [mm/s^2].
        printed_eq10_motion_time: and its motion time [s].
        paper: the paper's account.
    """

    case: int
    v_limit: float
    a_limit: float
    max_speed: float
    max_acceleration: float
    motion_time: float
    t_max_acceleration: float
    binding: str
    printed_eq10_max_acceleration: float
    printed_eq10_motion_time: float
    paper: str


def table3() -> list[Table3Row]:
    """Plan the three limit cases of Table 3 (task #2, beta = 0) with the corrected Eq. 10."""
    from .spline import CatmullRom
    from .timing import Limits, uniform_scale_factor

    knots = PAPER_TASKS["task2"]
    sp = CatmullRom.through(knots, 0.0)
    rows = []
    for i, (v, a, paper) in enumerate(PAPER_TABLE3, start=1):
        traj = plan(knots, beta=0.0, v_max=v, a_max=a)
        k_printed, _, _ = uniform_scale_factor(sp, Limits(v, a), printed=True)
        binding = "speed" if traj.max_speed() >= v * (1 - 1e-9) else "acceleration"
        # |a| is a convex quadratic per segment under uniform scaling: it peaks at a knot
        t_k = np.concatenate([traj.knot_times[:-1], traj.knot_times[1:] - 1e-12])
        t_peak = float(t_k[np.argmax(np.linalg.norm(traj.sample(t_k)[2], axis=1))])
        rows.append(Table3Row(i, v, a, traj.max_speed(), traj.max_acceleration(), traj.duration,
                              t_peak, binding, sp.max_acceleration_per_segment().max() / k_printed**2,
                              k_printed * sp.length_param, paper))
    return rows


def _comment(row: Table3Row, first: Table3Row) -> str:
    """One sentence comparing a Table 3 row with the paper's account."""
    if row.case == 1:
        return (f"The acceleration limit binds as in the paper (max {row.max_acceleration:.0f} "
                f"mm/s², here at t = {row.t_max_acceleration:.2f} s, the last knot, where the "
                f"paper reports t = 0), but the speed peaks at {row.max_speed:.0f} mm/s, not below "
                f"300 mm/s: the paper's figure matches neither its own Eq. 10 as printed "
                f"({row.printed_eq10_max_acceleration:.0f} mm/s², over the limit) nor the "
                "corrected form.")
    if row.case == 2:
        # Eq. 10 as printed with k = k_acc alone: T = L a_planned / a_limit (case 1 is acc-bound)
        acc_only = first.printed_eq10_motion_time * (1 - first.a_limit / row.a_limit)
        return (f"The acceleration limit binds ({row.max_acceleration:.0f} mm/s²); the motion "
                f"time drops by {first.motion_time - row.motion_time:.2f} s, not about 0.7 s. "
                f"The 0.7 s is what Eq. 10 as printed gives from the acceleration ratio alone "
                f"({acc_only:.2f} s); with Eq. 11's speed ratio it gives "
                f"{first.printed_eq10_motion_time - row.printed_eq10_motion_time:.2f} s at "
                f"{row.printed_eq10_max_acceleration:.0f} mm/s², "
                f"{row.printed_eq10_max_acceleration / row.a_limit:.1f}x the limit.")
    return (f"As in the paper the speed limit binds ({row.max_speed:.0f} mm/s) and the "
            f"acceleration stays below its limit ({row.max_acceleration:.0f} mm/s²).")


@dataclass(frozen=True)
class PaperResults:
    """What :func:`paper_simulation` measured.

    Attributes:
        out_dir: the folder written.
        durations: {task: {beta: motion time [s]}} at Table 3 case 1 limits.
        overshoot_mm: {task: {"catmull_rom" | "cubic": (n-1,) per-segment deviation [mm]}}.
        timing_ms: {task: {"catmull_rom" | "cubic": (mean, std)}} planning time measured here.
        table3: the three limit cases.
    """

    out_dir: Path
    durations: dict
    overshoot_mm: dict
    timing_ms: dict
    table3: list


def _time_ms(fn, repeats: int) -> tuple[float, float]:
    fn()
    t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        t.append((time.perf_counter() - t0) * 1e3)
    return float(np.mean(t)), float(np.std(t))


def paper_simulation(out_dir: str | os.PathLike, *, repeats: int = 20, rate_hz: float = 1000.0,
                     force: bool = False) -> PaperResults:
    """Regenerate the paper's simulation results into ``out_dir`` (created; must not exist
    unless ``force``).

    Args:
        out_dir: output folder.
        repeats: runs per planning-time measurement (Table 2; the paper used 20).
        rate_hz: sample rate of the trajectories and figures.
        force: write into an existing folder, overwriting its files.
    """
    from .planner import plot_trajectory
    from .plots import figure, save_figure

    out = Path(out_dir)
    if out.exists() and not force:
        raise OutputExistsError(out)
    out.mkdir(parents=True, exist_ok=True)
    limits = dict(v_max=1000.0, a_max=2000.0)  # Table 3 case 1, the paper's default case
    settings = dict(repeats=repeats, rate_hz=rate_hz, limits_mm=limits, betas=[0.0, 0.5, 1.0],
                    timing="uniform-scale (Eq. 10-12, k_acc = sqrt(a_max / a_r,max))")
    write_json(out / "settings.json", settings, force=force)
    durations, over, timing = {}, {}, {}
    for task, knots in PAPER_TASKS.items():
        write_points_csv(out / f"table1_{task}_knots.csv", knots, force=force)
        trajs = {b: plan(knots, beta=b, **limits) for b in (0.0, 0.5, 1.0)}
        durations[task] = {b: tr.duration for b, tr in trajs.items()}
        # Fig. 6-10: path, speed and acceleration per beta
        fig, ax = figure(1, 3, figsize=(15, 4.2))
        for b, tr in trajs.items():
            t, p, v, a = tr.sample_rate(rate_hz)
            ax[0].plot(p[:, 0], p[:, 1], label=f"beta={b:g}")
            ax[1].plot(t, np.linalg.norm(v, axis=1), label=f"beta={b:g}")
            ax[2].plot(t, np.linalg.norm(a, axis=1), label=f"beta={b:g}")
            tr.to_csv(out / f"{task}_beta{b:g}_trajectory.csv", rate_hz, force=force)
        ax[0].plot(knots[:, 0], knots[:, 1], "ko", mfc="none")
        ax[0].set(xlabel="x [mm]", ylabel="y [mm]", title=f"{task}: path", aspect="equal")
        ax[1].set(xlabel="t [s]", ylabel="speed [mm/s]", title="TCP speed")
        ax[2].set(xlabel="t [s]", ylabel="acceleration [mm/s²]", title="TCP acceleration")
        for axis in ax:
            axis.legend(fontsize=8)
        save_figure(fig, out / f"{task}_beta.png", force=force)
        plot_trajectory(trajs[1.0], out / f"{task}_beta1_detail.png", force=force)
        # Fig. 11-12: the cubic spline through the same knots at the same knot times
        tr = trajs[1.0]
        cs = cubic_spline(knots, tr.knot_times)
        over[task] = {"catmull_rom": overshoot(lambda t, tr=tr: tr.sample(t)[0], knots, tr.knot_times),
                      "cubic": overshoot(cs, knots, tr.knot_times)}
        fig, axis = figure(figsize=(7, 5))
        tt = np.linspace(0, tr.duration, 2001)
        axis.plot(*tr.sample(tt)[0][:, :2].T, label="Catmull-Rom (beta=1)")
        axis.plot(*cs(tt)[:, :2].T, "--", label="cubic spline (clamped)")
        axis.plot(knots[:, 0], knots[:, 1], "ko", mfc="none")
        for i, q in enumerate(knots):
            axis.annotate(str(i + 1), q[:2], textcoords="offset points", xytext=(4, 4))
        axis.set(xlabel="x [mm]", ylabel="y [mm]", aspect="equal",
                 title=f"{task}: Catmull-Rom vs cubic spline")
        axis.legend()
        save_figure(fig, out / f"{task}_cubic.png", force=force)
        # Table 2: planning time (plan + sample position, velocity, acceleration)
        t_grid = tr.times(rate_hz)

        def catmull(knots=knots):
            plan(knots, beta=1.0, **limits).sample_rate(rate_hz)

        def cubic(knots=knots, kt=tr.knot_times, t_grid=t_grid):
            c = cubic_spline(knots, kt)
            c(t_grid), c(t_grid, 1), c(t_grid, 2)

        timing[task] = {"catmull_rom": _time_ms(catmull, repeats), "cubic": _time_ms(cubic, repeats)}
    rows = table3()
    write_json(out / "table3.json", [asdict(r) for r in rows], force=force)
    # Fig. 13-14: speed and acceleration of the three cases
    fig, ax = figure(1, 2, figsize=(12, 4.2))
    for r in rows:
        tr = plan(PAPER_TASKS["task2"], beta=0.0, v_max=r.v_limit, a_max=r.a_limit)
        t, _, v, a = tr.sample_rate(rate_hz)
        lab = f"case {r.case}: {r.v_limit:g} mm/s, {r.a_limit:g} mm/s²"
        ax[0].plot(t, np.linalg.norm(v, axis=1), label=lab)
        ax[1].plot(t, np.linalg.norm(a, axis=1), label=lab)
    ax[0].set(xlabel="t [s]", ylabel="speed [mm/s]", title="Table 3 cases: speed (task #2, beta=0)")
    ax[1].set(xlabel="t [s]", ylabel="acceleration [mm/s²]", title="acceleration")
    for axis in ax:
        axis.legend(fontsize=8)
    save_figure(fig, out / "table3_cases.png", force=force)
    res = PaperResults(out, durations, over, timing, rows)
    _write_summary(res, force)
    return res


def _write_summary(res: PaperResults, force: bool) -> None:
    from .io import atomic_path

    lines = ["# The paper's simulation results, regenerated", "",
             "Knots of Table 1 (`table1_*_knots.csv`), limits of Table 3 case 1 (1000 mm/s, "
             "2000 mm/s²) unless stated, uniform-scale timing with the corrected Eq. 10.", "",
             "## Motion time per beta (Fig. 6-10)", "", "| task | beta = 0 | beta = 0.5 | beta = 1 |",
             "| --- | --- | --- | --- |"]
    for task, d in res.durations.items():
        lines.append(f"| {task} | " + " | ".join(f"{d[b]:.4f} s" for b in (0.0, 0.5, 1.0)) + " |")
    lines += ["", "Task #1 (equal segments) gives the same trajectory for every beta; task #2 does "
              "not.", "", "![task1](task1_beta.png)", "![task2](task2_beta.png)", "",
              "## Cubic spline comparison (Fig. 11-12): largest deviation from the knot polyline "
              "per segment [mm]", "", "| task | method | " + " | ".join(f"{i}-{i + 1}" for i in range(1, 5))
              + " |", "| --- | --- |" + " --- |" * 4]
    for task, d in res.overshoot_mm.items():
        for m, vals in d.items():
            lines.append(f"| {task} | {m} | " + " | ".join(f"{x:.2f}" for x in vals) + " |")
    lines += ["", "The cubic spline overshoots most between knots 3 and 4, as the paper found.", "",
              "![task1](task1_cubic.png)", "![task2](task2_cubic.png)", "",
              "## Table 2: planning time [ms], mean ± std (plan + sample position, velocity, "
              "acceleration at 1 kHz)", "", "| task | Catmull-Rom here | cubic here | "
              "Catmull-Rom paper (MATLAB) | cubic paper |", "| --- | --- | --- | --- | --- |"]
    for task, d in res.timing_ms.items():
        p = PAPER_TABLE2_MS[task]
        lines.append(f"| {task} | {d['catmull_rom'][0]:.3f} ± {d['catmull_rom'][1]:.3f} | "
                     f"{d['cubic'][0]:.3f} ± {d['cubic'][1]:.3f} | {p['catmull_rom'][0]} ± "
                     f"{p['catmull_rom'][1]} | {p['cubic'][0]} ± {p['cubic'][1]} |")
    lines += ["", "## Table 3: the three limit cases (task #2, beta = 0)", "",
              "| case | v limit | a limit | max speed | max acceleration | motion time | binding | "
              "Eq. 10 as printed: max acc, time | paper |", "| --- |" + " --- |" * 8]
    for r in res.table3:
        lines.append(f"| {r.case} | {r.v_limit:g} | {r.a_limit:g} | {r.max_speed:.1f} | "
                     f"{r.max_acceleration:.1f} | {r.motion_time:.4f} s | {r.binding} | "
                     f"{r.printed_eq10_max_acceleration:.0f} mm/s², {r.printed_eq10_motion_time:.3f} s | "
                     f"{r.paper} |")
    lines += [""] + [f"- Case {r.case}: {_comment(r, res.table3[0])}" for r in res.table3]
    lines += ["", "![table3](table3_cases.png)", ""]
    with atomic_path(res.out_dir / "summary.md", force) as tmp:
        tmp.write_text("\n".join(lines))
