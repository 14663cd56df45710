"""The paper's results regenerated: its simulations (§3) and its experiments as studies (§4).

:func:`paper_simulation` writes one folder: the Table 1 knots, paths / speeds / accelerations
for beta = 0, 0.5, 1 on both tasks, the cubic-spline comparison (its end conditions and knot
times stated, two measures of straying from the knots), Table 2 (planning time measured here
beside the paper's MATLAB figures), Table 3 at beta = 0 (the text) and beta = 1 with a verdict
per statement of the paper, Eq. 10 as printed against the corrected form, the figures,
``settings.json`` and ``summary.md``.

:func:`compare_knot_counts` is the paper's §4.2 comparison, the one implementation: the
largest distance (symmetric Hausdorff) between the path planned through the reference knots
(169) and the paths through fewer (85, 43). :func:`study_knot_counts` runs it on one scanned
sole; :func:`study_points` on the knots of full cell cycles.

:func:`study_points`, :func:`study_beta` and :func:`study_limits` run full cell cycles (scan,
knots, plan, robot, glue, bead) over several sole sizes and seeds and report mean and spread,
with the paper's method, this project's, or both side by side (:data:`METHODS`): the number of
knots (§4.2, with Fig. 20), beta with each knot spacing and dispenser physics (§4.3, with Fig.
23 and the bead along the path), and Table 3's limit cases on the sole rim.
"""

from __future__ import annotations

import contextlib
import logging
import os
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .baselines import CUBIC_END_CONDITIONS, chord_deviation, cubic_spline, overshoot_past_knots
from .checks import check_choice, check_int, check_number, check_points
from .errors import InputError, OutputExistsError
from .io import write_json, write_points_csv
from .knots import PAPER_COUNTS
from .planner import plan

__all__ = ["PAPER_TASKS", "PAPER_TABLE2_MS", "PAPER_TABLE3", "PAPER_TABLE3_CLAIMS", "Table3Row",
           "Table3Verdict", "table3", "table3_verdicts", "printed_eq10", "PaperResults",
           "paper_simulation", "KnotCountComparison", "compare_knot_counts", "study_knot_counts",
           "METHODS", "STUDY_METHODS", "StudyResult", "study_points", "study_beta", "study_limits"]

logger = logging.getLogger(__name__)

PAPER_TASKS = {
    "task1": np.array([(0, 0, 0), (100, 0, 0), (100, 100, 0), (200, 100, 0), (200, 0, 0)], float),
    "task2": np.array([(0, 0, 0), (100, 0, 0), (100, 200, 0), (400, 200, 0), (400, 0, 0)], float),
}
"""Table 1: knot positions (x, y, z) in mm."""

PAPER_TABLE2_MS = {"task1": {"catmull_rom": (20.7, 2.8), "cubic": (26.6, 4.1)},
                   "task2": {"catmull_rom": (21.8, 2.7), "cubic": (27.1, 3.9)}}
"""Table 2: planning time in ms (mean, std over 20 runs), MATLAB, i7 4 GHz."""

PAPER_TABLE3 = [(1000.0, 2000.0), (1000.0, 3000.0), (300.0, 3000.0)]
"""Table 3: the three limit cases (v_r,max in mm/s, a_r,max in mm/s^2), task #2; the text says
beta = 0."""

PAPER_TABLE3_CLAIMS = [
    # (case, the paper's statement, the number it names)
    (1, "max speed below 300 mm/s", "< 300 mm/s"),
    (1, "max acceleration 2000 mm/s² (= a_r,max) when time is zero", "2000 mm/s² at t = 0"),
    (2, "max acceleration becomes 3000 mm/s²", "3000 mm/s²"),
    (2, "motion time decreased by approximately 0.7 s (from case 1)", "≈ 0.7 s"),
    (3, "max speed equal to v_r,max = 300 mm/s", "300 mm/s"),
    (3, "max acceleration below a_r,max = 3000 mm/s²", "< 3000 mm/s²"),
]
"""The paper's account of Fig. 13-14, statement by statement (:func:`table3_verdicts`)."""


@dataclass(frozen=True)
class Table3Row:
    """One limit case of Table 3 as planned here (task #2, uniform-scale, corrected Eq. 10).

    Attributes:
        case: 1, 2 or 3.
        beta: the knot-time exponent.
        v_limit / a_limit: the robot's limits [mm/s], [mm/s^2].
        max_speed / max_acceleration: exact maxima of the planned trajectory.
        motion_time: duration [s].
        t_max_acceleration: when the acceleration peaks [s].
        binding: which limit is reached ("speed" or "acceleration").
        printed_eq10_k: Eq. 10-12's k as printed (``k_acc = a_max / a_r,max``, no square root).
        printed_eq10_max_acceleration: the acceleration that k gives [mm/s^2].
        printed_eq10_motion_time: and its motion time [s].
    """

    case: int
    beta: float
    v_limit: float
    a_limit: float
    max_speed: float
    max_acceleration: float
    motion_time: float
    t_max_acceleration: float
    binding: str
    printed_eq10_k: float
    printed_eq10_max_acceleration: float
    printed_eq10_motion_time: float


def table3(betas=(0.0, 1.0)) -> list[Table3Row]:
    """Plan Table 3's three limit cases on task #2 at each beta (uniform-scale, the corrected
    Eq. 10 ``k_acc = sqrt(a_max / a_r,max)``), with Eq. 10 as printed beside."""
    from .spline import CatmullRom
    from .timing import Limits, uniform_scale_factor

    knots = PAPER_TASKS["task2"]
    rows = []
    for beta in betas:
        beta = check_number(beta, "beta", low=0.0, high=1.0)
        sp = CatmullRom.through(knots, beta)
        for i, (v, a) in enumerate(PAPER_TABLE3, start=1):
            traj = plan(knots, beta=beta, v_max=v, a_max=a)
            k_printed, _, _ = uniform_scale_factor(sp, Limits(v, a), printed=True)
            binding = "speed" if traj.max_speed() >= v * (1 - 1e-9) else "acceleration"
            # |a| is a convex quadratic per segment under uniform scaling: it peaks at a knot
            t_k = np.concatenate([traj.knot_times[:-1], traj.knot_times[1:] - 1e-12])
            t_peak = float(t_k[np.argmax(np.linalg.norm(traj.sample(t_k)[2], axis=1))])
            rows.append(Table3Row(i, beta, v, a, traj.max_speed(), traj.max_acceleration(),
                                  traj.duration, t_peak, binding, float(k_printed),
                                  float(sp.max_acceleration_per_segment().max() / k_printed**2),
                                  float(k_printed * sp.length_param)))
    return rows


@dataclass(frozen=True)
class Table3Verdict:
    """One statement of the paper about Table 3, checked at each beta.

    Attributes:
        case: the case it is about.
        statement: what the paper says.
        paper: the number it names.
        values: {beta: what is planned here, as text}.
        holds: {beta: whether the statement is true of it}.
    """

    case: int
    statement: str
    paper: str
    values: dict
    holds: dict


def table3_verdicts(rows: list[Table3Row]) -> list[Table3Verdict]:
    """Check each of :data:`PAPER_TABLE3_CLAIMS` against the planned rows at every beta they
    hold (the 0.7 s statement: within 0.05 s, what "approximately 0.7 s" rounds from)."""
    by = {(r.beta, r.case): r for r in rows}
    betas = sorted({r.beta for r in rows})
    out = []
    for j, (case, statement, paper) in enumerate(PAPER_TABLE3_CLAIMS):
        values, holds = {}, {}
        for b in betas:
            r, first = by[(b, case)], by[(b, 1)]
            if j == 0:
                values[b], holds[b] = f"{r.max_speed:.1f} mm/s", r.max_speed < 300.0
            elif j == 1:
                values[b] = f"{r.max_acceleration:.0f} mm/s² at t = {r.t_max_acceleration:.2f} s"
                holds[b] = (abs(r.max_acceleration - r.a_limit) < 1e-6 * r.a_limit
                            and r.t_max_acceleration < 1e-6)
            elif j == 2:
                values[b] = f"{r.max_acceleration:.0f} mm/s²"
                holds[b] = abs(r.max_acceleration - 3000.0) < 1e-6 * 3000.0
            elif j == 3:
                dt = first.motion_time - r.motion_time
                values[b], holds[b] = f"{dt:.3f} s", abs(dt - 0.7) < 0.05
            elif j == 4:
                values[b] = f"{r.max_speed:.1f} mm/s"
                holds[b] = abs(r.max_speed - 300.0) < 1e-6 * 300.0
            else:
                values[b] = f"{r.max_acceleration:.0f} mm/s²"
                holds[b] = r.max_acceleration < 3000.0
        out.append(Table3Verdict(case, statement, paper, values, holds))
    return out


def printed_eq10(beta: float = 0.0, v_limit: float = 1000.0,
                 a_limits=(250.0, 500.0, 1000.0, 2000.0, 3000.0)) -> list[dict]:
    """Eq. 10 as printed (``k_acc = a_max / a_r,max``) against the corrected form on task #2.

    Under uniform scaling by k the acceleration scales with 1 / k^2, so the printed k gives
    ``a_max / k_acc^2 = a_r,max^2 / a_max``: above the limit when the scaled trajectory is faster
    than the unscaled one (k_acc < 1 in Eq. 12's notation, T_optimal = k T_motion), below it
    (needlessly slow) when it is slower (k_acc > 1).

    Returns:
        One dict per a_r,max: ``a_limit``, the unscaled ``a_planned`` [mm/s^2], the printed and
        corrected ``k``, the printed form's ``max_acceleration`` [mm/s^2] and ``ratio`` to the
        limit, and both motion times [s] (speed limit ``v_limit`` included in k).
    """
    from .spline import CatmullRom
    from .timing import Limits, uniform_scale_factor

    sp = CatmullRom.through(PAPER_TASKS["task2"], check_number(beta, "beta", low=0, high=1))
    a_plan = float(sp.max_acceleration_per_segment().max())
    out = []
    for a in a_limits:
        lim = Limits(float(v_limit), float(a))
        kp, kc = uniform_scale_factor(sp, lim, printed=True)[0], uniform_scale_factor(sp, lim)[0]
        out.append({"a_limit": float(a), "a_planned": a_plan, "k_printed": float(kp),
                    "k_corrected": float(kc), "max_acceleration": a_plan / kp**2,
                    "ratio": a_plan / kp**2 / a, "time_printed": float(kp * sp.length_param),
                    "time_corrected": float(kc * sp.length_param)})
    return out


@dataclass(frozen=True)
class PaperResults:
    """What :func:`paper_simulation` measured.

    Attributes:
        out_dir: the folder written.
        durations: {task: {beta: motion time [s]}} at Table 3 case 1 limits.
        chord_deviation_mm: {task: {"catmull_rom" | "cubic": (n-1,) per-segment largest distance
            from the knot chord [mm]}} (what the paper's Fig. 11-12 call overshoot).
        overshoot_mm: {task: {"catmull_rom" | "cubic": (n-1,) per-segment run past a knot along
            the chord [mm]}}.
        cubic_knot_times: {task: (n,) the knot times [s] both paths pass the knots at}.
        timing_ms: {task: {"catmull_rom" | "cubic": (mean, std)}} planning time measured here.
        table3: the three limit cases at each beta.
        verdicts: the paper's statements about Table 3, checked.
        printed_eq10: :func:`printed_eq10` at beta = 0.
    """

    out_dir: Path
    durations: dict
    chord_deviation_mm: dict
    overshoot_mm: dict
    cubic_knot_times: dict
    timing_ms: dict
    table3: list
    verdicts: list
    printed_eq10: list


def _time_ms(fn, repeats: int) -> tuple[float, float]:
    fn()
    t = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        t.append((time.perf_counter() - t0) * 1e3)
    return float(np.mean(t)), float(np.std(t))


@contextlib.contextmanager
def _staged(out_dir, force: bool):
    """A temporary sibling folder to write into, renamed onto ``out_dir`` when the block ends
    well (an existing ``out_dir`` is replaced only with ``force``); removed on any error, so
    ``out_dir`` holds a complete result or what it held before."""
    import shutil

    from .errors import OutputError

    out = Path(out_dir)
    if not os.fspath(out_dir).strip():
        raise OutputError("the output folder is empty; give a folder name", out_dir)
    if (out.exists() or out.is_symlink()) and not force:
        raise OutputExistsError(out)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out} exists and is not a folder", out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = out.parent / f".{out.name}.partial-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir()
    try:
        yield tmp
        if out.exists():
            shutil.rmtree(out)
        tmp.rename(out)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def paper_simulation(out_dir: str | os.PathLike, *, repeats: int = 20, rate_hz: float = 1000.0,
                     force: bool = False) -> PaperResults:
    """Regenerate the paper's simulation results into ``out_dir`` (a new folder, written whole
    or not at all; an existing one is replaced only with ``force``).

    Args:
        out_dir: output folder.
        repeats: runs per planning-time measurement (Table 2; the paper used 20), 1..1000.
        rate_hz: sample rate of the trajectories and figures, 10..10 000 Hz.
        force: replace an existing folder.
    """
    from .planner import plot_trajectory
    from .plots import figure, save_figure

    repeats = check_int(repeats, "repeats", low=1, high=1000)
    rate_hz = check_number(rate_hz, "rate_hz", low=10.0, high=10_000.0)
    v_lim, a_lim = 1000.0, 2000.0  # Table 3 case 1, the paper's default case
    limits = dict(v_max=v_lim, a_max=a_lim)
    settings = dict(repeats=repeats, rate_hz=rate_hz, limits_mm=limits, betas=[0.0, 0.5, 1.0],
                    timing="uniform-scale (Eq. 10-12, k_acc = sqrt(a_max / a_r,max))",
                    table3_betas=[0.0, 1.0], cubic=CUBIC_END_CONDITIONS)
    with _staged(out_dir, force) as out:
        write_json(out / "settings.json", settings)
        durations, dev, over, kt, timing = {}, {}, {}, {}, {}
        for task, knots in PAPER_TASKS.items():
            write_points_csv(out / f"table1_{task}_knots.csv", knots)
            trajs = {b: plan(knots, beta=b, v_max=v_lim, a_max=a_lim) for b in (0.0, 0.5, 1.0)}
            durations[task] = {b: tr.duration for b, tr in trajs.items()}
            # Fig. 6-10: path, speed and acceleration per beta
            fig, ax = figure(1, 3, figsize=(15, 4.2))
            for b, tr in trajs.items():
                t, p, v, a = tr.sample_rate(rate_hz)
                ax[0].plot(p[:, 0], p[:, 1], label=f"beta={b:g}")
                ax[1].plot(t, np.linalg.norm(v, axis=1), label=f"beta={b:g}")
                ax[2].plot(t, np.linalg.norm(a, axis=1), label=f"beta={b:g}")
                tr.to_csv(out / f"{task}_beta{b:g}_trajectory.csv", rate_hz)
            ax[0].plot(knots[:, 0], knots[:, 1], "ko", mfc="none")
            ax[0].set(xlabel="x [mm]", ylabel="y [mm]", title=f"{task}: path", aspect="equal")
            ax[1].set(xlabel="t [s]", ylabel="speed [mm/s]", title="TCP speed")
            ax[2].set(xlabel="t [s]", ylabel="acceleration [mm/s²]", title="TCP acceleration")
            for axis in ax:
                axis.legend(fontsize=8)
            save_figure(fig, out / f"{task}_beta.png")
            plot_trajectory(trajs[1.0], out / f"{task}_beta1_detail.png")
            # Fig. 11-12: the cubic spline through the same knots at the same knot times
            tr = trajs[1.0]
            kt[task] = tr.knot_times
            cs = cubic_spline(knots, tr.knot_times)
            cr_path = lambda t, tr=tr: tr.sample(t)[0]  # noqa: E731
            dev[task] = {"catmull_rom": chord_deviation(cr_path, knots, tr.knot_times),
                         "cubic": chord_deviation(cs, knots, tr.knot_times)}
            over[task] = {"catmull_rom": overshoot_past_knots(cr_path, knots, tr.knot_times),
                          "cubic": overshoot_past_knots(cs, knots, tr.knot_times)}
            fig, axis = figure(figsize=(7, 5))
            tt = np.linspace(0, tr.duration, 2001)
            axis.plot(*tr.sample(tt)[0][:, :2].T, label="Catmull-Rom (beta=1)")
            axis.plot(*cs(tt)[:, :2].T, "--", label="cubic spline (clamped, same knot times)")
            axis.plot(knots[:, 0], knots[:, 1], "ko", mfc="none")
            for i, q in enumerate(knots):
                axis.annotate(str(i + 1), q[:2], textcoords="offset points", xytext=(4, 4))
            axis.set(xlabel="x [mm]", ylabel="y [mm]", aspect="equal",
                     title=f"{task}: Catmull-Rom vs cubic spline")
            axis.legend()
            save_figure(fig, out / f"{task}_cubic.png")
            # Table 2: planning time (plan + sample position, velocity, acceleration)
            t_grid = tr.times(rate_hz)

            def catmull(knots=knots):
                plan(knots, beta=1.0, v_max=v_lim, a_max=a_lim).sample_rate(rate_hz)

            def cubic(knots=knots, kt=tr.knot_times, t_grid=t_grid):
                c = cubic_spline(knots, kt)
                c(t_grid), c(t_grid, 1), c(t_grid, 2)

            timing[task] = {"catmull_rom": _time_ms(catmull, repeats),
                            "cubic": _time_ms(cubic, repeats)}
        rows = table3()
        verdicts = table3_verdicts(rows)
        eq10 = printed_eq10()
        write_json(out / "table3.json", {"rows": [asdict(r) for r in rows],
                                         "verdicts": [asdict(v) for v in verdicts],
                                         "printed_eq10_beta0": eq10})
        # Fig. 13-14: speed and acceleration of the three cases, at both beta
        fig, ax = figure(2, 2, figsize=(12, 8))
        for j, beta in enumerate((0.0, 1.0)):
            for r in (r for r in rows if r.beta == beta):
                tr = plan(PAPER_TASKS["task2"], beta=beta, v_max=r.v_limit, a_max=r.a_limit)
                t, _, v, a = tr.sample_rate(rate_hz)
                lab = f"case {r.case}: {r.v_limit:g} mm/s, {r.a_limit:g} mm/s²"
                ax[j, 0].plot(t, np.linalg.norm(v, axis=1), label=lab)
                ax[j, 1].plot(t, np.linalg.norm(a, axis=1), label=lab)
            ax[j, 0].set(xlabel="t [s]", ylabel="speed [mm/s]",
                         title=f"Table 3 cases: speed (task #2, beta = {beta:g})")
            ax[j, 1].set(xlabel="t [s]", ylabel="acceleration [mm/s²]",
                         title=f"acceleration (beta = {beta:g})")
        for axis in ax.ravel():
            axis.legend(fontsize=8)
        save_figure(fig, out / "table3_cases.png")
        res = PaperResults(Path(out_dir), durations, dev, over, kt, timing, rows, verdicts, eq10)
        _write_summary(res, out)
    return res


def _write_summary(res: PaperResults, out: Path) -> None:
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
              "## Cubic spline comparison (Fig. 11-12)", "",
              f"The cubic spline: {CUBIC_END_CONDITIONS}; C2 inside. Both paths pass the knots at "
              "the same knot times: the Catmull-Rom's at beta = 1 (chordal, Eq. 4) under case 1's "
              "limits, " + "; ".join(f"{task}: " + ", ".join(f"{t:.3f}" for t in kt) + " s"
                                    for task, kt in res.cubic_knot_times.items()) + ".", "",
              "Per segment between knots i and i + 1 (1-based): **chord deviation**, the largest "
              "distance of the path from the chord between the two knots (the sideways bulge the "
              "paper's Fig. 11-12 call overshoot), and **overshoot past a knot**, how far the path "
              "runs beyond either knot along the chord's direction [mm].", "",
              "| task | method | measure | " + " | ".join(f"{i}-{i + 1}" for i in range(1, 5)) + " |",
              "| --- | --- | --- |" + " --- |" * 4]
    for task in res.chord_deviation_mm:
        for m in ("catmull_rom", "cubic"):
            for name, d in (("chord deviation", res.chord_deviation_mm),
                            ("overshoot past a knot", res.overshoot_mm)):
                lines.append(f"| {task} | {m} | {name} | "
                             + " | ".join(f"{x:.2f}" for x in d[task][m]) + " |")
    lines += ["", "The cubic spline bulges most between knots 3 and 4 of both tasks, as the paper "
              "found; neither path runs past a knot along its chord.", "",
              "![task1](task1_cubic.png)", "![task2](task2_cubic.png)", "",
              "## Table 2: planning time [ms], mean ± std (plan + sample position, velocity, "
              "acceleration at 1 kHz)", "", "| task | Catmull-Rom here | cubic here | "
              "Catmull-Rom paper (MATLAB) | cubic paper |", "| --- | --- | --- | --- | --- |"]
    for task, d in res.timing_ms.items():
        p = PAPER_TABLE2_MS[task]
        lines.append(f"| {task} | {d['catmull_rom'][0]:.3f} ± {d['catmull_rom'][1]:.3f} | "
                     f"{d['cubic'][0]:.3f} ± {d['cubic'][1]:.3f} | {p['catmull_rom'][0]} ± "
                     f"{p['catmull_rom'][1]} | {p['cubic'][0]} ± {p['cubic'][1]} |")
    lines += ["", "## Table 3: the three limit cases (task #2), at beta = 0 and beta = 1", "",
              "The paper's text says beta = 0. Planned here with uniform scaling and the corrected "
              "Eq. 10 (`k_acc = sqrt(a_max / a_r,max)`: acceleration scales with the square of "
              "time).", "",
              "| beta | case | v limit | a limit | max speed | max acceleration | peak at | "
              "motion time | binding |", "| --- |" + " --- |" * 8]
    for r in res.table3:
        lines.append(f"| {r.beta:g} | {r.case} | {r.v_limit:g} | {r.a_limit:g} | "
                     f"{r.max_speed:.1f} | {r.max_acceleration:.1f} | {r.t_max_acceleration:.2f} s |"
                     f" {r.motion_time:.4f} s | {r.binding} |")
    betas = sorted({r.beta for r in res.table3})
    lines += ["", "### The paper's statements, checked", "",
              "| case | the paper says | paper | " + " | ".join(f"beta = {b:g}" for b in betas)
              + " |", "| --- | --- | --- |" + " --- |" * len(betas)]
    for v in res.verdicts:
        lines.append(f"| {v.case} | {v.statement} | {v.paper} | " + " | ".join(
            f"{v.values[b]} {'✓' if v.holds[b] else '✗'}" for b in betas) + " |")
    held = {b: sum(v.holds[b] for v in res.verdicts) for b in betas}
    best = max(betas, key=lambda b: held[b])
    lines += ["", "Statements that hold: " + ", ".join(f"{held[b]} of {len(res.verdicts)} at "
                                                       f"beta = {b:g}" for b in betas)
              + (f". Table 3's figures are those of beta = {best:g}"
                 + (", and the text's \"beta is set to 0\" is most likely a slip." if best else ".")
                 if held[best] == len(res.verdicts) else "."),
              "", "### Eq. 10 as printed (`k_acc = a_max / a_r,max`, no square root)", "",
              "Uniform scaling by k divides the acceleration by k², so the printed form gives "
              "`a_r,max² / a_max`: it **breaks the acceleration limit whenever it speeds a "
              "trajectory up** (`k_acc < 1` in Eq. 12's `T_optimal = k T_motion`: the "
              "acceleration of the unscaled knot times is below the limit) and is **only "
              "over-cautious when it slows one down** (`k_acc > 1`). Task #2 at beta = 0 "
              "(unscaled, one time unit per segment):", "",
              "| a_r,max | unscaled max acc | k printed | k corrected | printed: max acc | "
              "/ limit | printed: time | corrected: time |", "| --- |" + " --- |" * 7]
    for e in res.printed_eq10:
        lines.append(f"| {e['a_limit']:g} | {e['a_planned']:.0f} | {e['k_printed']:.3f} | "
                     f"{e['k_corrected']:.3f} | {e['max_acceleration']:.0f} | {e['ratio']:.2f}x | "
                     f"{e['time_printed']:.3f} s | {e['time_corrected']:.3f} s |")
    r1 = {(r.beta, r.case): r for r in res.table3}
    lines += ["", "At Table 3's own limits the printed form breaks the limit at both beta "
              "(case 1: " + ", ".join(f"beta = {b:g}: {r1[(b, 1)].printed_eq10_max_acceleration:.0f}"
                                      " mm/s²" for b in betas) + " against 2000); at beta = 1 "
              "the unscaled knot times are the chord lengths in mm, so the unscaled motion is "
              "slow and every case is sped up.", "", "![table3](table3_cases.png)", ""]
    with atomic_path(out / "summary.md") as tmp:
        tmp.write_text("\n".join(lines))


# ---- the paper's §4.2 comparison: paths through 169, 85 and 43 knots -----------------------------
@dataclass(frozen=True, eq=False)
class KnotCountComparison:
    """Paths planned through knot sets of different sizes along one loop, each against the first.

    Attributes:
        counts: knots in each set, the reference first (the paper: 169, 85, 43).
        beta: knot-time exponent of the plans.
        closed: the planner's loop mode, ``"paper"`` or ``"periodic"``.
        knots: the knot sets, (n_i, 3) each, in mm, in the frame they were given in.
        paths: the planned paths, (samples, 3) each, mm, same frame.
        max_distance_mm: per set, the symmetric Hausdorff distance in [mm] between its planned
            path and the reference's (0 for the reference): the paper's "maximum positional
            difference".
    """

    counts: tuple[int, ...]
    beta: float
    closed: str
    knots: tuple[np.ndarray, ...]
    paths: tuple[np.ndarray, ...]
    max_distance_mm: tuple[float, ...]

    def rows(self) -> list[dict]:
        """One dict per knot set, ready for a CSV table."""
        return [{"n_knots": n, "reference": self.counts[0], "closed": self.closed,
                 "beta": self.beta, "max_distance_mm": d}
                for n, d in zip(self.counts, self.max_distance_mm, strict=True)]


def compare_knot_counts(knot_sets, *, beta: float = 1.0, closed: str = "paper",
                        samples: int = 20000) -> KnotCountComparison:
    """The paper's §4.2 / Fig. 20: plan through each knot set, measure how far each path lies
    from the reference (the first set's) path.

    Args:
        knot_sets: two or more (n_i, 3) knot arrays in mm along the same loop, one frame,
            loop not repeated; the first is the reference (the paper: 169, then 85 and 43).
        beta: knot-time exponent (the paper glues with beta = 1, chordal).
        closed: ``"paper"`` (the paper's loop: first knot repeated, rest to rest) or
            ``"periodic"`` (C1 at the seam).
        samples: points per planned path (the distance is exact to about half their spacing).

    Returns:
        The comparison; the paper reports about 2 mm for 43 vs 169 knots, under 1 mm for 85.

    Raises:
        InputError: fewer than two sets, a set of fewer than 4 knots or not (n, 3) finite, a
            bad mode.
    """
    from .geometry import hausdorff
    from .knots import planned_loop

    sets = tuple(check_points(k, f"knot_sets[{i}]", min_rows=4) for i, k in enumerate(knot_sets))
    if len(sets) < 2:
        raise InputError(f"compare at least two knot sets, got {len(sets)}")
    paths = tuple(planned_loop(k, beta=beta, closed=closed, samples=samples) for k in sets)
    dist = tuple(0.0 if i == 0 else hausdorff(p, paths[0]) for i, p in enumerate(paths))
    return KnotCountComparison(tuple(len(k) for k in sets), float(beta), closed, sets, paths, dist)


def study_knot_counts(out_dir, *, spec=None, yaw_deg: float = 0.0, seed: int = 0,
                      counts=PAPER_COUNTS, beta: float = 1.0,
                      force: bool = False) -> dict[str, KnotCountComparison]:
    """§4.2 on one scanned sole: plan through 169, 85 and 43 knots of its rim, both loop modes.

    A generated sole is scanned with the default scanner, its rim found and resampled to each
    count at equal arc length, and :func:`compare_knot_counts` run with the paper's loop and
    the periodic one. Writes ``knot_counts.csv`` (per mode and count: the largest distance to
    the reference path), ``knot_counts.md`` and ``knot_counts.png`` (the paper loop's paths, and
    each path's distance to the reference along it) into ``out_dir`` (created if needed;
    nothing is written if one of them exists, unless ``force``).

    Args:
        out_dir: output folder.
        spec: the generated sole (:class:`cell.sole.SoleSpec`, default EU 42 right).
        yaw_deg: the sole's yaw on the belt [deg].
        seed: seed of the scanner noise.
        counts: knot counts, the reference first.
        beta: knot-time exponent.
        force: overwrite existing files.

    Returns:
        ``{"paper": comparison, "periodic": comparison}``.
    """
    from .conveyor import SolePose
    from .geometry import arc_length, distance_to_loop
    from .io import atomic_path, check_writable
    from .knots import resample_knots
    from .plots import figure, save_figure
    from .rim import extract_rim
    from .scanner import scan
    from .sole import SoleSpec, make_sole

    out = Path(out_dir)
    files = {k: out / f"knot_counts.{k}" for k in ("csv", "md", "png")}
    for path in files.values():  # all or nothing
        check_writable(path, force)
    spec = spec or SoleSpec()
    sole = make_sole(spec)
    cloud = scan(sole, pose=SolePose(0.0, 0.0, yaw_deg), rng=np.random.default_rng(seed)).points_sole
    rim = extract_rim(cloud)
    knots = [resample_knots(rim, n).positions for n in counts]
    res = {c: compare_knot_counts(knots, beta=beta, closed=c) for c in ("paper", "periodic")}
    rows = [r for c in res.values() for r in c.rows()]

    out.mkdir(parents=True, exist_ok=True)
    _write_table(files["csv"], rows, force)
    ref = res["paper"].counts[0]
    lines = [f"# Paths through {', '.join(map(str, counts))} knots (paper §4.2, Fig. 20)", "",
             f"EU {spec.size_eu:g} {spec.side} sole, yaw {yaw_deg:g} deg, scanner seed {seed}: "
             f"{len(cloud)} points, rim {rim.length_mm:.1f} mm. Planner: beta = {beta:g}. "
             f"Distance: the symmetric Hausdorff distance between the planned paths.", "",
             f"| knots | loop | max distance to the {ref}-knot path, mm |", "| --- | --- | --- |"]
    lines += [f"| {r['n_knots']} | {r['closed']} | {r['max_distance_mm']:.3f} |" for r in rows]
    lines += ["", "The paper: about 2 mm for 43 vs 169 knots, under 1 mm for 85 vs 169.", "",
              "![paths](knot_counts.png)", ""]
    with atomic_path(files["md"], force) as tmp:
        tmp.write_text("\n".join(lines))

    paper = res["paper"]
    fig, (ax, ax2) = figure(2, 1, figsize=(10, 8), gridspec_kw={"height_ratios": [3, 2]})
    for i, (n, k, line) in enumerate(zip(paper.counts, paper.knots, paper.paths, strict=True)):
        style = ("k-", "b--", "r:", "g-.")[i % 4]
        ax.plot(line[:, 0], line[:, 1], style, lw=1, label=f"{n} knots")
        if i:
            ax.plot(k[:, 0], k[:, 1], style[0] + "o", ms=2.5)
            ax2.plot(arc_length(line, closed=False), distance_to_loop(line, paper.paths[0]),
                     style, lw=1, label=f"{n} knots: max {paper.max_distance_mm[i]:.2f} mm")
    ax.set_aspect("equal")
    ax.set(xlabel="x [mm]", ylabel="y [mm]", title=f"planned paths (the paper's loop, beta = {beta:g})")
    ax.legend(fontsize=8)
    ax2.set(xlabel="arc length from the heel [mm]", ylabel=f"distance to the {ref}-knot path [mm]")
    ax2.legend(fontsize=8)
    save_figure(fig, files["png"], force=force)
    return res


# ---- the paper's experiments as studies on the simulated cell (§4) ------------------------------
METHODS = {
    # the paper's: uniform scaling (Eq. 10-12), the loop closed by repeating the first knot
    # (rest to rest, a corner at the seam), constant flow (its experiment's), its knots every
    # k-th scanned rim point (§4.2: 43 of 262)
    "paper": {"timing": "uniform-scale", "closed": "paper", "knot_spacing": "subsample",
              "glue": {"flow_mode": "constant"}},
    # this project's defaults (RunSettings()): constant speed, a C1 periodic loop, flow
    # synchronised with the TCP speed, knots at equal arc length
    "solecell": {"timing": "constant-speed", "closed": "periodic", "knot_spacing": "arc",
                 "glue": {"flow_mode": "speed-synchronised"}},
}
"""The two methods a study runs, as RunSettings overrides. The paper's sole is EU 42 (the
default sole's 290 x 105 x 25 mm), which every default size list includes."""

STUDY_METHODS = ("paper", "solecell", "both")
"""What ``--method`` takes: one of :data:`METHODS`, or both side by side (the default)."""

DEFAULT_SIZES = (38.0, 42.0, 46.0)
"""Sole sizes a study runs by default (EU 42 is the paper's 290 mm sole)."""
DEFAULT_SEEDS = (0, 1, 2)
"""Seeds a study runs by default."""
PAPER_SIZE_EU = 42.0


@dataclass(frozen=True)
class StudyResult:
    """A study's outputs.

    Attributes:
        name: ``points``, ``beta`` or ``limits``.
        out_dir: its folder (``runs/`` holds one run folder per cycle).
        rows: one dict per cycle (method, variant, size, seed, its settings and numbers).
        summary: one dict per method and variant: mean and std of every metric over sizes and
            seeds.
        figures: the figure files written (names in ``out_dir``).
    """

    name: str
    out_dir: Path
    rows: list
    summary: list
    figures: tuple = ()

    def entry(self, method: str, variant: str) -> dict:
        """The summary of one method's variant."""
        for e in self.summary:
            if e["method"] == method and e["variant"] == variant:
                return e
        raise KeyError((method, variant))


_METRICS = ("cycle_time_s", "speed_cv", "knot_spacing_cv", "width_mean_mm", "width_std_mm",
            "width_p1_mm", "width_p99_mm", "width_range_mm", "width_max_deviation_mm",
            "width_max_deviation_all_mm", "seam_excess_volume_mm3", "seam_max_width_mm",
            "seam_extent_mm", "offset_mean_mm", "coverage", "knot_error_max_mm",
            "path_max_diff_mm", "max_speed_mm_s", "max_acceleration_mm_s2", "jerk_max_mm_s3",
            "acceleration_step_max_mm_s2", "ik_slowdown", "underdosed_length_mm")
"""Every cycle's numbers (``cycles.csv``); widths are away from the seam unless named ``_all``."""

_SETTING_COLUMNS = ("beta", "timing", "closed", "knot_spacing", "flow_mode", "dispenser", "n_knots")


def _cycle_row(res) -> dict:
    """The study metrics of one cycle, from its in-memory result (:class:`cell.cellrun.CellResult`)."""
    traj = res.trajectory
    t = traj.times(res.settings.rate_hz)
    speed = np.linalg.norm(traj.sample(t)[1], axis=1)
    cruise = speed[(t > 0.1 * t[-1]) & (t < 0.9 * t[-1])]
    h, stages = res.summary, res.stages
    row = {k: h[k] for k in _METRICS if k in h}
    row.update(speed_cv=float(cruise.std() / cruise.mean()), knot_spacing_cv=res.knots.spacing_cv,
               knot_error_max_mm=h.get("knot_error_max_mm", float("nan")),
               max_speed_mm_s=stages["plan"]["max_speed_mm_s"],
               max_acceleration_mm_s2=stages["plan"]["max_acceleration_mm_s2"],
               ik_slowdown=stages["ik"]["slowdown"])
    return row


def _methods(method: str) -> tuple[str, ...]:
    method = check_choice(method, "method", STUDY_METHODS)
    return tuple(METHODS) if method == "both" else (method,)


def _variant_settings(base, method: dict, overrides: dict, size, seed):
    """The RunSettings of one cycle: ``base``, the method's overrides, the variant's (a
    ``glue`` entry may name a dispenser preset under ``"preset"``), the size and seed."""
    from .cellrun import RunSettings
    from .dispenser import GLUE_PRESETS

    d = base.to_dict()
    kw = {**method, **overrides}
    glue = {**method.get("glue", {}), **overrides.get("glue", {})}
    kw.pop("glue", None)
    preset = glue.pop("preset", None)
    if preset is not None:
        glue.update(GLUE_PRESETS[check_choice(preset, "glue preset", GLUE_PRESETS)])
    d.update(kw, seed=int(seed))
    d["sole"] = {**d["sole"], "size_eu": float(size)}
    d["glue"] = {**d["glue"], **glue}
    return RunSettings.from_dict(d)


def _path_distances(rows: list, knots: list, reference: str) -> None:
    """Add ``path_max_diff_mm`` to each cycle: :func:`compare_knot_counts` of the paths planned
    through its knots (``knots[i]`` of ``rows[i]``, (n, 3) mm) and through the ``reference``
    variant's knots of the same method, sole and scan, with that method's loop and beta."""
    for key in dict.fromkeys((r["method"], r["size_eu"], r["seed"]) for r in rows):
        group = sorted((i for i, r in enumerate(rows)
                        if (r["method"], r["size_eu"], r["seed"]) == key),
                       key=lambda i: rows[i]["variant"] != reference)  # the reference first
        first = rows[group[0]]
        cmp = compare_knot_counts([knots[i] for i in group], beta=first["beta"],
                                  closed=first["closed"])
        for i, d in zip(group, cmp.max_distance_mm, strict=True):
            rows[i]["path_max_diff_mm"] = d


def _summarise(rows: list, methods, variants) -> list:
    """Mean and std of every metric per method and variant."""
    summary = []
    for m in methods:
        for v in variants:
            sel = [r for r in rows if r["method"] == m and r["variant"] == v]
            if not sel:
                continue
            entry = {"method": m, "variant": v, "cycles": len(sel),
                     **{k: sel[0][k] for k in _SETTING_COLUMNS}}
            for metric in _METRICS:
                vals = np.array([r.get(metric, np.nan) for r in sel], dtype=float)
                if np.isfinite(vals).any():
                    entry[f"{metric}_mean"] = float(np.nanmean(vals))
                    entry[f"{metric}_std"] = float(np.nanstd(vals))
            summary.append(entry)
    return summary


def _run_study(name: str, out_dir, variants: dict, *, methods, sizes, seeds, base, progress: bool,
               force: bool, run_figures: bool, report, reference: str | None = None,
               method_settings: dict | None = None) -> StudyResult:
    """Run every method's variants (dicts of RunSettings overrides) for every size and seed;
    ``method_settings`` replaces :data:`METHODS` (what each method overrides).

    Every cycle's settings are built (and so checked) before anything is written; the folder is
    written whole or not at all. ``report(out, res, kept)`` writes the study's figures and
    ``summary.md`` into the folder being built and returns the figures' names; ``kept[(method,
    variant)]`` holds the figure sole's cycles (:func:`_figure_sole`): (CellResult, (K, 3) its
    scan's sole points, decimated, belt frame).
    """
    from tqdm import tqdm

    from .cellrun import RunSettings, run_cell

    sizes = tuple(check_number(s, "size", low=35, high=48) for s in sizes)
    seeds = tuple(check_int(s, "seed", low=0) for s in seeds)
    if not sizes or not seeds:
        raise InputError("a study needs at least one size and one seed")
    base = base or RunSettings()
    if not isinstance(base, RunSettings):
        raise InputError(f"base must be RunSettings, got {type(base).__name__}")
    ms = {m: (method_settings or METHODS)[m] for m in methods}
    jobs = [(m, v, size, seed, _variant_settings(base, ms[m], variants[v], size, seed))
            for size in sizes for seed in seeds for m in methods for v in variants]
    fig_sole = _figure_sole(sizes, seeds)
    with _staged(out_dir, force) as out:
        write_json(out / "settings.json", {
            "study": name, "sizes": list(sizes), "seeds": list(seeds), "methods": list(methods),
            "method_settings": ms, "variants": variants, "base": base.to_dict()})
        rows, knots, kept = [], [], {}
        for m, v, size, seed, s in tqdm(jobs, desc=f"study {name}", disable=not progress):
            run_dir = out / "runs" / f"{m}_{v}_eu{size:g}_seed{seed}"
            cycle = run_cell(s, run_dir, figures=run_figures, replay=False)
            rows.append({"method": m, "variant": v, "size_eu": size, "seed": seed,
                         "run": f"runs/{run_dir.name}", "beta": s.beta, "timing": s.timing,
                         "closed": s.closed, "knot_spacing": s.knot_spacing,
                         "flow_mode": s.glue.flow_mode, "dispenser": s.glue.preset or "custom",
                         "n_knots": s.n_knots, **_cycle_row(cycle)})
            knots.append(cycle.knots.positions)
            if (size, seed) == fig_sole:
                pts = cycle.scan.points_belt
                pts = pts[pts[:, 2] > 1.0]
                kept[(m, v)] = (cycle, pts[:: max(1, len(pts) // 40_000)])
        if reference is not None:
            _path_distances(rows, knots, reference)
        summary = _summarise(rows, methods, variants)
        _write_table(out / "cycles.csv", rows)
        _write_table(out / "summary.csv", summary)
        result = StudyResult(name, Path(out_dir), rows, summary)
        result = StudyResult(name, Path(out_dir), rows, summary,
                             tuple(report(out, result, kept, fig_sole, ms)))
    return result


def _figure_sole(sizes, seeds) -> tuple[float, int]:
    """The (size, seed) whose cycles the study's figures show: the paper's EU 42 if run."""
    size = PAPER_SIZE_EU if PAPER_SIZE_EU in sizes else sizes[0]
    return size, seeds[0]


def _write_table(path: Path, rows: list, force: bool = False) -> None:
    from .io import atomic_path

    keys = list(dict.fromkeys(k for r in rows for k in r))
    with atomic_path(path, force) as tmp:
        lines = [",".join(keys)]
        for r in rows:
            lines.append(",".join(f"{r[k]:.6g}" if isinstance(r.get(k), float) else
                                  ("" if r.get(k) is None else str(r.get(k))) for k in keys))
        tmp.write_text("\n".join(lines) + "\n")


def _table(summary: list, methods, variants, metrics) -> list[str]:
    """A markdown table, one row per variant, each metric's mean ± std per method side by side."""
    by = {(e["method"], e["variant"]): e for e in summary}
    head = [f"{m} ({meth})" for m in metrics for meth in methods]
    lines = ["| variant | " + " | ".join(head) + " |", "| --- |" + " --- |" * len(head)]
    for v in variants:
        cells = []
        for metric in metrics:
            for meth in methods:
                e = by.get((meth, v), {})
                cells.append(f"{e[metric + '_mean']:.3g} ± {e[metric + '_std']:.2g}"
                             if metric + "_mean" in e else "-")
        lines.append(f"| {v} | " + " | ".join(cells) + " |")
    return lines


def _markdown(out: Path, res: StudyResult, title: str, intro: list, metrics: list,
              figures: list, ms: dict, variants, extra: tuple = ()) -> None:
    from .io import atomic_path

    sizes = sorted({r["size_eu"] for r in res.rows})
    seeds = sorted({r["seed"] for r in res.rows})
    lines = [f"# Study: {title}", "", *intro, "",
             "Methods: " + "; ".join(f"**{m}** = " + ", ".join(
                 f"{k} {v}" for k, v in {**s, **s.get('glue', {})}.items() if k != "glue")
                 for m, s in ms.items()) + ".", "",
             f"{len(res.rows)} cycles over EU sizes {', '.join(f'{s:g}' for s in sizes)} and "
             f"seeds {', '.join(map(str, seeds))}; mean ± std over them (`summary.csv`; every "
             "cycle in `cycles.csv`, its run folder under `runs/`). Widths are taken away from "
             "the seam (where the cycle starts and ends); the seam has its own columns.", "",
             *_table(res.summary, list(ms), variants, metrics)]
    if PAPER_SIZE_EU in sizes and len(sizes) > 1:
        only = _summarise([r for r in res.rows if r["size_eu"] == PAPER_SIZE_EU], list(ms),
                          variants)
        lines += ["", f"EU {PAPER_SIZE_EU:g} only (the paper's 290 mm sole):", "",
                  *_table(only, list(ms), variants, metrics)]
    lines += ["", *extra, ""] + [f"![{f}]({f})" for f in figures] + [""]
    with atomic_path(out / "summary.md") as tmp:
        tmp.write_text("\n".join(lines))


def _bar_figure(out: Path, res: StudyResult, metrics: list, methods, variants) -> str:
    from .plots import figure, save_figure

    fig, ax = figure(1, len(metrics), figsize=(4.6 * len(metrics), 4.2))
    ax = np.atleast_1d(ax)
    width = 0.8 / len(methods)
    for a, metric in zip(ax, metrics, strict=True):
        for j, m in enumerate(methods):
            es: list[dict] = [next((e for e in res.summary
                                    if e["method"] == m and e["variant"] == v), {})
                              for v in variants]
            a.bar(np.arange(len(variants)) + (j - (len(methods) - 1) / 2) * width,
                  [e.get(metric + "_mean", np.nan) for e in es], width,
                  yerr=[e.get(metric + "_std", 0.0) for e in es], capsize=2, label=m, alpha=0.85)
        a.set_xticks(range(len(variants)), list(variants), rotation=40, ha="right", fontsize=7)
        a.set_title(metric, fontsize=10)
        a.legend(fontsize=7)
    fig.suptitle(f"study {res.name}: mean ± std over sizes and seeds")
    name = f"{res.name}.png"
    save_figure(fig, out / name)
    return name


def _fig20(out: Path, kept: dict, methods, counts, fig_sole) -> str:
    """Fig. 20: the paths through 169, 85 and 43 knots over the scanned sole (top view), each
    method a row; the largest difference from the 169-knot path marked and shown close up."""
    from .geometry import distance_to_loop
    from .knots import planned_loop
    from .plots import figure, save_figure

    fig, ax = figure(len(methods), 2, figsize=(16, 5.2 * len(methods)),
                     gridspec_kw={"width_ratios": [2.3, 1]}, squeeze=False)
    styles = ("k-", "b--", "r:", "g-.")
    for row, m in enumerate(methods):
        res, pts = kept[(m, f"n{counts[0]}")]
        s = res.settings
        paths = [planned_loop(kept[(m, f"n{n}")][0].knots.positions, beta=s.beta,
                              closed=s.closed, samples=20000) for n in counts]
        for a in ax[row]:
            a.scatter(pts[:, 0], pts[:, 1], c=pts[:, 2], s=0.2, cmap="Greys", alpha=0.5,
                      linewidths=0)
        marks = []
        for i, (n, path) in enumerate(zip(counts, paths, strict=True)):
            knots = kept[(m, f"n{n}")][0].knots.positions
            for a in ax[row]:
                a.plot(path[:, 0], path[:, 1], styles[i % 4], lw=1.0 if i else 1.4,
                       label=f"{n} knots" if a is ax[row, 0] else None)
                a.plot(knots[:, 0], knots[:, 1], styles[i % 4][0] + ".", ms=3)
            if i:
                d = distance_to_loop(path, paths[0])
                j = int(np.argmax(d))
                marks.append((n, path[j], d[j]))
        n, p, d = max(marks, key=lambda q: q[2])
        for a in ax[row]:
            a.plot(*p[:2], "o", ms=14, mfc="none", mec="m", mew=1.5)
        ax[row, 0].annotate(f"largest difference: {n} vs {counts[0]} knots, {d:.2f} mm", p[:2],
                            xytext=(20, 25), textcoords="offset points", color="m", fontsize=9,
                            arrowprops=dict(arrowstyle="->", color="m"))
        for _n, p2, _d in marks:
            ax[row, 0].plot(*p2[:2], "x", color="m", ms=6)
        ax[row, 0].set(aspect="equal", xlabel="belt x [mm]", ylabel="belt y [mm]",
                       title=f"{m} method ({s.knot_spacing} knots, {s.closed} loop, beta "
                             f"{s.beta:g}): paths over the scanned EU {fig_sole[0]:g} sole")
        ax[row, 0].legend(fontsize=8, loc="upper right")
        ax[row, 1].set(aspect="equal", xlim=(p[0] - 15, p[0] + 15), ylim=(p[1] - 15, p[1] + 15),
                       xlabel="belt x [mm]", title=f"close up: {d:.2f} mm")
    name = "fig20_paths.png"
    save_figure(fig, out / name)
    return name


def study_points(out_dir, *, sizes=DEFAULT_SIZES, seeds=DEFAULT_SEEDS, counts=PAPER_COUNTS,
                 method: str = "both", beta: float = 1.0, base=None, progress: bool = True,
                 run_figures: bool = False, force: bool = False) -> StudyResult:
    """§4.2: plan through 169, 85 and 43 knots of the scanned rim, with the paper's method
    (every k-th scanned rim point, its loop) and this project's (arc-length knots, a C1 loop).

    ``path_max_diff_mm``: the largest distance between each cycle's planned path and the
    169-knot one's (:func:`compare_knot_counts`; the paper: about 2 mm for 43, under 1 mm for
    85); the bead's width and offset; Fig. 20 (``fig20_paths.png``) on the EU 42 sole.

    Args:
        out_dir: the study's folder (new; replaced only with ``force``).
        sizes, seeds: the soles (EU sizes) and seeds run.
        counts: knot counts, the reference first.
        method: one of :data:`STUDY_METHODS`.
        beta: the knot-time exponent (the paper glues with 1).
        base: settings every cycle starts from (default ``RunSettings()``).
        progress: a progress bar.
        run_figures: write each cycle's own PNG figures too.
        force: replace an existing folder.
    """
    methods = _methods(method)
    counts = tuple(check_int(n, "knot count", low=4) for n in counts)
    beta = check_number(beta, "beta", low=0.0, high=1.0)
    variants = {f"n{n}": {"n_knots": n, "beta": beta} for n in counts}
    metrics = ["path_max_diff_mm", "knot_spacing_cv", "knot_error_max_mm", "width_mean_mm",
               "width_std_mm", "offset_mean_mm", "coverage", "cycle_time_s"]

    def report(out, res, kept, fig_sole, ms):
        figs = [_bar_figure(out, res, ["path_max_diff_mm", "width_std_mm", "offset_mean_mm"],
                            methods, variants), _fig20(out, kept, methods, counts, fig_sole)]
        _markdown(out, res, "number of knots (§4.2)", [
            "The paper reports a maximum path difference of about 2 mm between 43 and 169 knots "
            "and under 1 mm between 85 and 169, and little difference in the glue. "
            "`path_max_diff_mm` is the symmetric Hausdorff distance between each cycle's planned "
            f"path and the {counts[0]}-knot one's, with the method's own loop."],
            metrics, figs, ms, variants)
        return figs

    return _run_study("points", out_dir, variants, methods=methods, sizes=sizes, seeds=seeds,
                      base=base, progress=progress, force=force, run_figures=run_figures,
                      report=report, reference=f"n{counts[0]}")


def _fig23(out: Path, kept: dict, methods, betas, key, rate_hz: float) -> str:
    """Fig. 23: TCP speed, acceleration and jerk against time for each beta, a column per
    method; the acceleration's steps at the knots (where the jerk is a Dirac) marked."""
    from .plots import figure, save_figure

    fig, ax = figure(3, len(methods), figsize=(7.5 * len(methods), 10), squeeze=False,
                     sharex="col")
    for col, m in enumerate(methods):
        for b in betas:
            traj = kept[(m, key(b))][0].trajectory
            t, _, v, a = traj.sample_rate(rate_hz)
            j = traj.jerk(t)
            lab = f"beta = {b:g} (T = {traj.duration:.2f} s)"
            line, = ax[0, col].plot(t, np.linalg.norm(v, axis=1), lw=1, label=lab)
            ax[1, col].plot(t, np.linalg.norm(a, axis=1), lw=1, color=line.get_color())
            ax[2, col].plot(t, np.linalg.norm(j, axis=1), lw=0.8, color=line.get_color(),
                            label=f"beta = {b:g}: max {traj.max_jerk():.3g} mm/s³ between steps")
            st = traj.acceleration_steps()
            k = st.at_knot
            ax[1, col].plot(st.t_s[k], st.magnitude_mm_s2[k], "v", ms=2.5, color=line.get_color())
        s = kept[(m, key(betas[0]))][0].settings
        ax[0, col].set(ylabel="TCP speed [mm/s]", title=f"{m} method: {s.timing}, {s.closed} loop, "
                                                        f"{s.n_knots} {s.knot_spacing} knots")
        ax[1, col].set(ylabel="TCP acceleration [mm/s²]\n(▼: its step at a knot)")
        top = max(kept[(m, key(b))][0].trajectory.max_jerk() for b in betas)
        ax[2, col].set(ylabel="TCP jerk between steps [mm/s³]", xlabel="t [s]", yscale="log",
                       ylim=(top * 1e-3, top * 2))
        ax[0, col].legend(fontsize=8)
        ax[2, col].legend(fontsize=7)
    name = "fig23_speed_acc_jerk.png"
    save_figure(fig, out / name)
    return name


def _bead_figure(out: Path, kept: dict, methods, betas, glues, key) -> str:
    """The bead's width along the path per beta (rows) and method (columns), one line per
    dispenser preset, the seam and its window marked."""
    from .plots import figure, save_figure
    from .quality import _wrapped_spans

    fig, ax = figure(len(betas), len(methods), figsize=(8 * len(methods), 2.8 * len(betas)),
                     squeeze=False, sharex="col")
    for col, m in enumerate(methods):
        for row, b in enumerate(betas):
            a = ax[row, col]
            for g in glues:
                rep = kept[(m, key(b, g))][0].bead
                w = np.where(rep.covered, rep.width_mm, np.nan)
                st = rep.away_stats
                a.plot(rep.s_mm, w, lw=0.8, label=f"{g}: away range {st['range']:.2f} mm, max dev "
                                                  f"{st['max_deviation']:.2f} mm")
            seam = rep.seam
            if seam:
                a.axvline(seam["s_mm"], color="tab:orange", lw=1)
                win = seam["window_mm"]
                for x0, x1 in _wrapped_spans(seam["s_mm"] - win, 2 * win, rep.path_length_mm):
                    a.axvspan(x0, x1, color="tab:orange", alpha=0.1, lw=0)
            a.set(ylabel=f"beta {b:g}: width [mm]")
            a.legend(fontsize=7, loc="upper right")
            if row == 0:
                a.set_title(f"{m} method: bead width along the glue path (seam in orange)")
        ax[-1, col].set_xlabel("arc length along the glue path [mm]")
    name = "bead_width_beta.png"
    save_figure(fig, out / name)
    return name


def study_beta(out_dir, *, sizes=DEFAULT_SIZES, seeds=DEFAULT_SEEDS, betas=(0.0, 0.5, 1.0),
               n_knots: int = 43, spacings=("arc", "scan-lines", "subsample"),
               glues=("ideal", "realistic"), method: str = "both", base=None,
               progress: bool = True, run_figures: bool = False,
               force: bool = False) -> StudyResult:
    """§4.3: beta = 0 / 0.5 / 1 with each knot spacing and dispenser preset, with the paper's
    method and this project's: TCP speed uniformity, jerk, and the bead away from the seam and
    at it; Fig. 23 (speed, acceleration, jerk) and the bead's width along the path.

    Args:
        out_dir: the study's folder (new; replaced only with ``force``).
        sizes, seeds: the soles (EU sizes) and seeds run.
        betas: knot-time exponents.
        n_knots: knots per cycle (the paper: 43).
        spacings: knot spacings (:data:`cell.knots.KNOT_SPACINGS`); only uneven knots make beta
            matter.
        glues: dispenser presets (:data:`cell.dispenser.GLUE_PRESETS`).
        method: one of :data:`STUDY_METHODS`.
        base, progress, run_figures, force: as :func:`study_points`.
    """
    from .dispenser import GLUE_PRESETS
    from .knots import KNOT_SPACINGS

    methods = _methods(method)
    betas = tuple(check_number(b, "beta", low=0.0, high=1.0) for b in betas)
    spacings = tuple(check_choice(s, "spacing", KNOT_SPACINGS) for s in spacings)
    glues = tuple(check_choice(g, "glue preset", GLUE_PRESETS) for g in glues)
    n_knots = check_int(n_knots, "n_knots", low=4)
    if not (betas and spacings and glues):
        raise InputError("the beta study needs at least one beta, spacing and glue preset")

    def key(b, g=glues[0], sp=None):
        return f"b{b:g}_{sp or fig_spacing}_{g}"

    fig_spacing = "subsample" if "subsample" in spacings else spacings[0]
    variants = {key(b, g, sp): {"beta": b, "n_knots": n_knots, "knot_spacing": sp,
                                "glue": {"preset": g}}
                for sp in spacings for g in glues for b in betas}
    metrics = ["speed_cv", "knot_spacing_cv", "width_mean_mm", "width_std_mm", "width_range_mm",
               "width_max_deviation_mm", "width_max_deviation_all_mm", "seam_excess_volume_mm3",
               "seam_max_width_mm", "seam_extent_mm", "jerk_max_mm_s3", "cycle_time_s"]

    def report(out, res, kept, fig_sole, ms):
        figs = [_bar_figure(out, res, ["speed_cv", "width_range_mm", "width_max_deviation_all_mm"],
                            methods, variants),
                _fig23(out, kept, methods, betas, key, base_rate),
                _bead_figure(out, kept, methods, betas, glues, lambda b, g: key(b, g))]
        _markdown(out, res, "knot-time exponent beta, knot spacing and dispenser physics (§4.3)", [
            f"The paper reports, with {n_knots} knots, an even bead at beta = 1 and \"narrow and "
            "non-uniform sections ... and maximum 4 mm deviation ... in width\" at beta = 0. That "
            "4 mm compares with `width_range_mm` (widest minus narrowest section away from the "
            "seam); `width_max_deviation_mm` is the largest departure from the mean away from the "
            "seam, `width_max_deviation_all_mm` the same over every bin, the seam's blob included "
            "(what ranked beta = 1 no better than beta = 0 before the seam had its own metrics).",
            "", "Variants: `b<beta>_<knot spacing>_<dispenser preset>`. `speed_cv`: coefficient of "
            "variation of the planned TCP speed over the middle 80 % of the cycle; "
            "`knot_spacing_cv`: of the knots' spacing (0 = even)."],
            metrics, figs, ms, variants)
        return figs

    from .cellrun import RunSettings

    base_rate = (base or RunSettings()).rate_hz
    return _run_study("beta", out_dir, variants, methods=methods, sizes=sizes, seeds=seeds,
                      base=base, progress=progress, force=force, run_figures=run_figures,
                      report=report)


def study_limits(out_dir, *, sizes=DEFAULT_SIZES, seeds=DEFAULT_SEEDS, betas=(0.0, 1.0),
                 method: str = "both", base=None, progress: bool = True,
                 run_figures: bool = False, force: bool = False) -> StudyResult:
    """Table 3's three limit cases on the sole rim at each beta: the paper's method
    (uniform-scale) and this project's with the law that uses the limits (time-optimal, a C1
    loop): achieved maxima, cycle time, IK slow-down, bead.

    Args: as :func:`study_points`; ``betas``: knot-time exponents (the paper's text: 0).
    """
    methods = _methods(method)
    betas = tuple(check_number(b, "beta", low=0.0, high=1.0) for b in betas)
    variants = {}
    for i, (v, a) in enumerate(PAPER_TABLE3, start=1):
        for b in betas:
            variants[f"case{i}_b{b:g}"] = {"beta": b, "v_max_mm_s": v, "a_max_mm_s2": a,
                                           "speed_mm_s": min(100.0, v)}
    metrics = ["cycle_time_s", "max_speed_mm_s", "max_acceleration_mm_s2", "jerk_max_mm_s3",
               "ik_slowdown", "width_std_mm", "underdosed_length_mm", "coverage"]
    # this project's method here times with time-optimal: constant speed would not use the limits
    ms = {**METHODS, "solecell": {**METHODS["solecell"], "timing": "time-optimal"}}

    def report(out, res, kept, fig_sole, ms):
        figs = [_bar_figure(out, res, ["cycle_time_s", "max_speed_mm_s", "max_acceleration_mm_s2"],
                            methods, variants)]
        _markdown(out, res, "Table 3's limit cases on the sole rim", [
            "Cases: 1 = 1000 mm/s, 2000 mm/s²; 2 = 1000 mm/s, 3000 mm/s²; 3 = 300 mm/s, 3000 "
            "mm/s²; each at every beta. The solecell method here times with `time-optimal` "
            "(its default, constant speed, would not use the limits), its flow synchronised with "
            "the speed (nominal at 100 mm/s, capped at 3x). `ik_slowdown` > 1: the arm's joint "
            "velocity limits forced a slower cycle than planned; `underdosed_length_mm`: path "
            "over which the synchronised flow was held at the pump's cap."],
            metrics, figs, ms, variants)
        return figs

    return _run_study("limits", out_dir, variants, methods=methods, sizes=sizes, seeds=seeds,
                      base=base, progress=progress, force=force, run_figures=run_figures,
                      report=report, method_settings=ms)
