"""Benchmark of the robot station: IK samples per second (DLS vs PyBullet's IK) and execution speed.

The task: a 290 x 105 mm rounded-rectangle rim at the station, 100 mm/s with ramps from and to
rest, sampled at 1 kHz (about 7.3 s, 7,300 samples), nozzle down, on the project's arm. Both IK
methods meet the same residuals (1e-3 mm, 1e-3 deg) from the same seed. Execution runs the joint
trajectory under position control at 1 ms steps and is compared with real time and with a bare
``stepSimulation`` loop of the same length on the same world (the floor any execution pays).

Run: ``.venv/bin/python benchmarks/bench_robot.py [--repeat 3]``. Timings on a shared machine are
noisy: read the ratios, which are measured in the same run.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pybullet as pb

from cell.robot import CellLayout, execute, load_station, nozzle_down, solve_ik
from cell.world import World


def rim_samples(a=145.0, b=52.5, z=25.0, speed=100.0, accel=1000.0, rate=1000.0):
    """World-frame TCP samples (t, positions) of a superellipse rim at the station."""
    th = np.linspace(0, 2 * np.pi, 2000, endpoint=False) + np.pi
    c, s = np.cos(th), np.sin(th)
    loop = np.column_stack([a * np.sign(c) * np.sqrt(np.abs(c)), b * np.sign(s) *
                            np.sqrt(np.abs(s)), np.full(len(th), z)])
    closed = np.vstack([loop, loop[:1]])
    arc = np.concatenate([[0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    ramp = 2 * speed / accel
    total = arc[-1] / speed + ramp
    t = np.arange(0.0, total, 1 / rate)

    def ramp_dist(u):
        return speed * ramp * (u - np.sin(np.pi * u) / np.pi) / 2

    d = np.where(t < ramp, ramp_dist(np.clip(t / ramp, 0, 1)), speed * (t - ramp / 2))
    d = np.where(t > total - ramp, arc[-1] - ramp_dist(np.clip((total - t) / ramp, 0, 1)), d)
    pos = np.column_stack([np.interp(d, arc, closed[:, k]) for k in range(3)])
    return t, CellLayout().sole_to_world(pos)


def best_of(repeat, fn):
    """(best wall time in s, last result) of ``repeat`` calls."""
    best, out = np.inf, None
    for _ in range(repeat):
        start = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - start)
    return best, out


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeat", type=int, default=3, help="best of this many runs")
    args = parser.parse_args(argv)

    t, pos = rim_samples()
    rot = nozzle_down(len(pos))
    with World() as world:
        arm = load_station(world)
        n = len(t)
        print(f"task: {n} samples over {t[-1]:.2f} s ({arm.urdf.name}, {arm.dof} joints)")

        res = {}
        for method in ("dls", "pybullet"):
            wall, jt = best_of(args.repeat, lambda m=method: solve_ik(arm, pos, rot, t_s=t, method=m))
            res[method] = wall
            print(f"IK {method:9s}: {n / wall:8.0f} samples/s  (residual max "
                  f"{jt.position_residual_mm.max():.1e} mm / {jt.orientation_residual_deg.max():.1e}"
                  " deg)")
        print(f"IK dls / pybullet speed ratio: {res['pybullet'] / res['dls']:.2f}x")

        jt = solve_ik(arm, pos, rot, t_s=t)
        steps = int(round(jt.duration / world.timestep_s))

        def bare():
            for _ in range(steps):
                pb.stepSimulation(physicsClientId=world.client)

        def hook(i, t_s, p, r, v):
            pass

        wall_bare, _ = best_of(args.repeat, bare)
        wall_exec, log = best_of(args.repeat, lambda: execute(world, arm, jt))
        wall_hook, _ = best_of(args.repeat, lambda: execute(world, arm, jt, on_step=hook))
        sim = steps * world.timestep_s
        print(f"execution: {steps} steps of {1e3 * world.timestep_s:g} ms = {sim:.2f} s simulated")
        print(f"  bare stepSimulation loop : {sim / wall_bare:6.1f}x real time")
        print(f"  execute                  : {sim / wall_exec:6.1f}x real time "
              f"({wall_exec / wall_bare:.2f}x the bare loop; "
              f"{1e6 * (wall_exec - wall_bare) / steps:.1f} us/step of overhead)")
        print(f"  execute + empty on_step  : {sim / wall_hook:6.1f}x real time "
              f"({1e6 * (wall_hook - wall_exec) / steps:.1f} us/step for the hook's arguments)")
        print(f"  tracking error mean {log.error_mean_mm:.3f} mm, max {log.error_max_mm:.3f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
