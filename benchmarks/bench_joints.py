"""Joint motion on the default cycle per arm, and the joint-limit timing law against toppra.

1. Per arm (the built-in Indy7; pybullet_data's kuka iiwa, xarm6 and panda, with the profiles
   of ``tests/robot_cases.py`` that the README shows): the default cycle's peak |q''| and jerk
   per joint with the nozzle frames slerped knot to knot (before: IK at every 1 kHz sample,
   finite differences) and splined (now: the joint path and its exact derivatives); and the
   cycle time with and
   without joint limits, on the default cycle (constant speed 100 mm/s) and a fast one
   (time-optimal, 500 mm/s, 2000 mm/s^2).
2. The joint-limit law against toppra 0.6 on the built-in arm's fast cycle: the same path (the
   joint path q(u) and the TCP path P(u) as one 9-D path), the same constraints (joint velocity
   and acceleration limits, TCP speed and acceleration per axis: box constraints, which toppra
   expresses). toppra's duration on grids of 250 ... 16 000 points against its 16 k optimum;
   ours; the limits sampled between grid points (toppra holds them at its grid points only);
   solve time (CPU, best of interleaved repeats) of ours against toppra at the coarsest grid
   whose duration is within 1 % of its 16 k optimum, both measured here.

Run: ``.venv/bin/python benchmarks/bench_joints.py [--arms indy7,kuka_iiwa,xarm6,panda] [--repeat 5]``
"""

from __future__ import annotations

import argparse
import dataclasses
import logging
import sys
from pathlib import Path

import numpy as np

from cell.cellrun import RunSettings, stage_ik, stage_knots, stage_plan, stage_scan, stage_sole
from cell.errors import CellError
from cell.world import World

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))
from bench_robot import best_of  # noqa: E402  (this thread's CPU time, best of repeats)
from robot_cases import arm_profiles  # noqa: E402  (the README's profile of each arm)

ARMS = arm_profiles()  # name -> (RobotProfile, CellLayout)

FAST = dict(timing="time-optimal", v_max_mm_s=500.0, a_max_mm_s2=2000.0)


def front(settings):
    """The cycle up to the knots at the station (world frame): (knots, world shift)."""
    rngs = [np.random.default_rng(s) for s in np.random.SeedSequence(settings.seed).spawn(4)]
    sole, pose = stage_sole(settings, rngs[0], rngs[1])
    with World() as world:
        belt, _, scan = stage_scan(world, settings, sole, pose, rngs[2])
        knots = stage_knots(settings, scan.points_belt, (settings.n_knots,))[settings.n_knots]
        enc = settings.layout.station_x_mm - pose.x_mm
        belt.move_to(enc)
        return dataclasses.replace(knots, positions=belt.belt_to_world(knots.positions))


def slerped(settings, traj, knots, arm):
    """Before: nozzle frames slerped knot to knot, IK at every sample, finite differences."""
    from cell.ik import solve_ik
    from cell.toolframes import offset_along_tool, tool_rotations

    t = traj.times(settings.rate_hz)
    rot = tool_rotations(knots.normals, knots.tangents, traj.knot_phase(t))
    tcp = offset_along_tool(traj.sample(t)[0], rot, settings.standoff_mm)
    jt = solve_ik(arm, tcp, rot, t_s=t, slow_down=False)
    return jt  # velocities, accelerations and jerks by finite differences


def peaks(jt):
    m = jt.motion_summary()
    return (np.array(list(m["max_acceleration_rad_s2"].values())),
            np.array(list(m["max_jerk_rad_s3"].values())))


def per_arm(name, case, knots):
    profile, layout = case
    for label, extra in (("default", {}), ("fast", FAST)):
        s = RunSettings(robot=profile, layout=layout, **extra)
        traj = stage_plan(s, knots.positions)
        try:
            with World() as world:
                arm, timed, jt, *_ = stage_ik(world, s, traj, knots, ())
                before = slerped(s, traj, knots, arm) if label == "default" else None
        except CellError as exc:
            print(f"{name:8s} {label:8s} failed: {exc}")
            continue
        acc, jerk = peaks(jt)
        print(f"{name:8s} {label:8s} cycle {traj.duration:7.3f} s without joint limits, "
              f"{jt.duration:7.3f} s with ({jt.duration / traj.duration:.3f}x); joints "
              f"{', '.join(jt.joint_names)}")
        print(f"{'':17s} max |q''| rad/s^2: {np.array2string(acc, precision=2)}"
              f"  (limit {jt.acceleration_limit[0]:g})")
        print(f"{'':17s} max jerk rad/s^3 : {np.array2string(jerk, precision=0)}")
        if before is not None:
            b_acc, b_jerk = peaks(before)
            print(f"{'':17s} slerped before  : max |q''| {np.array2string(b_acc, precision=1)}, "
                  f"max jerk {np.array2string(b_jerk, precision=0)}")


def versus_toppra(knots, repeat):
    try:
        import toppra
        import toppra.algorithm as algo
        import toppra.constraint as constraint
    except ImportError:
        print("toppra not installed (pip install .[dev]): skipped")
        return
    from cell.jointlimits import joint_peaks, solve_joint_path
    from cell.planner import DEFAULT_GRID
    from cell.station import load_station
    from cell.timing import Limits, grid_breaks, phase_plane
    from cell.toolframes import nozzle_frames, path_arc_length, tcp_along

    logging.getLogger("toppra").setLevel(logging.ERROR)
    s = RunSettings(**FAST)
    limits = Limits(s.v_max_mm_s, s.a_max_mm_s2, per_axis=True)
    free = __import__("cell").plan(knots.positions, beta=s.beta, v_max=limits.v_max,
                                   a_max=limits.a_max, timing="time-optimal", closed=True,
                                   per_axis=True)
    sp = free.spline
    ends = path_arc_length(sp, sp.params)
    frames = nozzle_frames(knots.normals, knots.tangents, ends[:-1], loop_mm=float(ends[-1]),
                           smoothing_mm=s.joints.normal_smoothing_mm,
                           max_tilt_deg=s.joints.max_tilt_deg)
    ours_grids = (500, 1000, DEFAULT_GRID)
    with World() as world:  # the joint path on each grid ours is tried on; toppra gets the finest
        arm = load_station(world, s.layout)
        paths = {g: solve_joint_path(arm, grid_breaks(sp, g),
                                     lambda u: tcp_along(sp, frames, u, s.standoff_mm))
                 for g in ours_grids}
    path = paths[DEFAULT_GRID]
    end = float(sp.params[-1])

    class Path(toppra.interpolator.AbstractGeometricPath):  # joints then TCP, s in [0, 1]
        dof, path_interval, waypoints = path.dof + 3, np.array([0.0, 1.0]), None

        def __call__(self, x, order=0):
            u = np.atleast_1d(x) * end
            return np.hstack([path.evaluate(u)[order], sp.evaluate(u, order=order)[order]]) \
                * end**order

    vel = np.concatenate([path.velocity_limit, [limits.v_max] * 3])
    acc = np.concatenate([path.acceleration_limit, [limits.a_max] * 3])
    cons = [constraint.JointVelocityConstraint(np.column_stack([-vel, vel])),
            constraint.JointAccelerationConstraint(np.column_stack([-acc, acc]))]

    def solve_toppra(n):
        inst = algo.TOPPRA(cons, Path(), gridpoints=np.linspace(0.0, 1.0, n + 1),
                           parametrizer="ParametrizeConstAccel")
        return inst.compute_trajectory()

    def ours(g):
        return phase_plane(sp, limits, joints=paths[g])

    def sampled_ratio(fn_qd_qdd):
        qd, qdd = fn_qd_qdd
        return float((np.abs(qd) / vel).max()), float((np.abs(qdd) / acc).max())

    def toppra_limits(tr):
        t = np.linspace(0.0, tr.duration, 400_001)
        return sampled_ratio((tr(t, 1), tr(t, 2)))

    def our_limits(law, jp):
        t = np.linspace(0.0, law.duration, 400_001)
        u, ud, udd = law.param(t)
        q, q1, q2 = jp.evaluate(u)
        p1, p2 = sp.evaluate(u, order=2)[1:]
        d1, d2 = np.hstack([q1, p1]), np.hstack([q2, p2])
        return sampled_ratio((d1 * ud[:, None], d2 * ud[:, None] ** 2 + d1 * udd[:, None]))

    print(f"\n2) joint-limit law vs toppra {toppra.__name__} on the built-in arm's fast cycle "
          f"({len(knots.positions)} knots, {free.arc_length():.0f} mm; toppra's joint path on "
          f"{len(path.params) - 1} intervals; limits: joints {np.round(path.velocity_limit, 2).tolist()} "
          f"rad/s, {path.acceleration_limit[0]:g} rad/s^2; TCP {limits.v_max:g} mm/s, "
          f"{limits.a_max:g} mm/s^2 per axis)")
    print(f"task-space limits only: {free.duration:.4f} s")
    reference = solve_toppra(16_000)
    best = reference.duration
    grids = (250, 500, 1000, 2000, 4000, 8000)
    results = {}
    for n in grids:
        wall, tr = best_of(repeat if n <= 2000 else 1, lambda n=n: solve_toppra(n))
        results[n] = (wall, tr.duration)
        v, a = toppra_limits(tr)
        print(f"toppra grid {n:6d}: {1e3 * wall:8.2f} ms, duration {tr.duration:.4f} s "
              f"({100 * (tr.duration / best - 1):+.2f} % of its 16 k optimum {best:.4f} s); "
              f"sampled max |q'|/limit {v:.3f}, |q''|/limit {a:.3f}")
    within = [n for n in grids if all(abs(results[m][1] / best - 1) <= 0.01 for m in grids
                                      if m >= n)]
    n_ok = within[0] if within else grids[-1]
    ours_ok = None
    for g in ours_grids:
        wall, law = best_of(repeat, lambda g=g: ours(g))
        v, a = our_limits(law, paths[g])
        peak = joint_peaks(paths[g], law)
        err = law.duration / best - 1
        if ours_ok is None and all(ours(m).duration / best - 1 <= 0.01 for m in ours_grids
                                   if m >= g):
            ours_ok = g
        print(f"ours   grid {len(law.u) - 1:6d}: {1e3 * wall:8.2f} ms, duration {law.duration:.4f} s "
              f"({100 * err:+.2f} %); sampled max |q'|/limit {v:.3f}, |q''|/limit {a:.6f} "
              f"(exact joint peak {peak.ratio:.6f}), stretch {law.stretch:.5f}")
    ours_ok = ours_ok or ours_grids[-1]
    # interleaved repeats: a burst of load hits both alike
    runs = [(best_of(1, lambda: ours(ours_ok))[0], best_of(1, lambda: solve_toppra(n_ok))[0])
            for _ in range(repeat)]
    t_ours, t_toppra = min(r[0] for r in runs), min(r[1] for r in runs)
    law = ours(ours_ok)
    print(f"speed, each at its coarsest grid within 1 % of the 16 k optimum (from there up): "
          f"toppra {n_ok} points {1e3 * t_toppra:.2f} ms / ours {len(law.u) - 1} intervals "
          f"{1e3 * t_ours:.2f} ms = {t_toppra / t_ours:.2f}x (target >= 10x); duration ours / "
          f"toppra 16 k = {law.duration / best:.4f} (target <= 1.01)")
    # toppra's optimum holds its limits at its grid points only: stretched in time until its
    # sampled peaks hold them too (velocities scale 1/c, accelerations 1/c^2), it is feasible
    v16, a16 = toppra_limits(reference)
    c = max(1.0, v16, float(np.sqrt(a16)))
    print(f"toppra 16 k stretched {c:.5f}x to hold every limit between its grid points too: "
          f"{best * c:.4f} s; ours / that = {law.duration / (best * c):.4f}")

def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--arms", default=",".join(ARMS), help="comma-separated (empty: none): "
                        + ", ".join(ARMS))
    parser.add_argument("--repeat", type=int, default=5, help="best of this many runs")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.ERROR)
    knots = front(RunSettings())
    print("1) the default cycle's joints per arm (peaks over the cycle; jerk: the change of "
          "acceleration between 1 kHz samples)")
    for name in filter(None, args.arms.split(",")):
        per_arm(name, ARMS[name], knots)
    versus_toppra(knots, args.repeat)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
