"""Benchmark of the robot station: IK samples per second (DLS vs PyBullet's IK) and execution speed.

The task: a 290 x 105 mm rounded-rectangle rim at the station, 100 mm/s with ramps from and to
rest, sampled at 1 kHz (about 7.3 s, 7,300 samples), nozzle down, on the project's arm. Both IK
methods meet the same residuals (1e-3 mm, 1e-3 deg) from the same seed. Execution runs the joint
trajectory under position control at 1 ms steps and is compared with real time and with a bare
``stepSimulation`` loop of the same length on the same world (the floor any execution pays).

It also prices the IK's FK (``cell.ik``): one call of its compiled URDF chain (with the
Jacobian) against PyBullet's FK called directly and through :class:`cell.world.World`'s
mm-valued methods (``set_joint_positions`` + ``link_poses``); and the work
around the IK, each against the DLS IK's time: the search for the start configuration
(``cell.startpose``), the collision check of the joint path against the stand, the belt and a
sole-sized block (``cell.collisions``), and the motor-torque check (``cell.execute``); the
batched numpy FK of a whole trajectory against PyBullet's FK sample by sample; and the joint
path's IK on a 2 000-interval grid (``cell.jointlimits.solve_joint_path``) as it runs (every
``COARSE_STEP``-th point in order, then every point at once by the batched DLS) against every
point in order (``COARSE_STEP = 1``).

Run: ``.venv/bin/python benchmarks/bench_robot.py [--repeat 3]``. Timings on a shared machine are
noisy: read the ratios, which are measured in the same run (and times are CPU times).
"""

from __future__ import annotations

import argparse
import time
from unittest import mock

import numpy as np

from cell.collisions import Clearances, check_path, surface_points
from cell.execute import execute, torque_demand
from cell.ik import _Kinematics, solve_ik
from cell.startpose import find_start
from cell.station import CellLayout, load_station
from cell.toolframes import nozzle_down
from cell.world import M_PER_MM, World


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
    """(best time in s, last result) of ``repeat`` calls. The time is this thread's CPU time:
    PyBullet in DIRECT mode computes in the calling thread, so on an idle machine it is the wall
    time, and on a shared one it leaves out the time other processes took the core."""
    best, out = np.inf, None
    for _ in range(repeat):
        start = time.thread_time()
        out = fn()
        best = min(best, time.thread_time() - start)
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
        q0 = find_start(arm, pos, rot).q_rad  # the same seed for both methods

        res = {}
        for method in ("dls", "pybullet"):
            wall, jt = best_of(args.repeat, lambda m=method: solve_ik(arm, pos, rot, t_s=t, method=m,
                                                                      q0=q0))
            res[method] = wall
            print(f"IK {method:9s}: {n / wall:8.0f} samples/s  (residual max "
                  f"{jt.position_residual_mm.max():.1e} mm / {jt.orientation_residual_deg.max():.1e}"
                  " deg)")
        print(f"IK dls / pybullet speed ratio: {res['pybullet'] / res['dls']:.2f}x")

        jt = solve_ik(arm, pos, rot, t_s=t, q0=q0)
        around_the_ik(world, arm, pos, rot, jt, res["dls"], args.repeat)
        steps = int(round(jt.duration / world.timestep_s))

        def bare():
            world.step(steps)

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
        fk_routing(world, arm, args.repeat)
        batched_fk(arm, jt.q_rad, args.repeat)
        grid_ik(arm, pos, rot, q0, args.repeat)
    return 0


def grid_ik(arm, pos, rot, q0, repeat):
    """The joint path's IK on a 2 000-interval grid of the task: as it runs against every point
    solved in order."""
    from cell import jointlimits

    u = np.linspace(0.0, 1.0, 2001)
    s = np.linspace(0.0, 1.0, len(pos))

    def tcp(x):
        k = np.minimum(np.searchsorted(s, x), len(pos) - 1)
        return pos[k], rot[k]

    def solve(step):
        with mock.patch.object(jointlimits, "COARSE_STEP", step):
            return jointlimits.solve_joint_path(arm, u, tcp, q0=q0, rounds=0)

    ours, path = best_of(repeat, lambda: solve(jointlimits.COARSE_STEP))
    one, ref = best_of(repeat, lambda: solve(1))
    dq = np.abs(path.evaluate(u)[0] - ref.evaluate(u)[0]).max()
    print(f"grid IK ({len(u)} points): in order every {jointlimits.COARSE_STEP}th + batched "
          f"{1e3 * ours:.0f} ms, every point in order {1e3 * one:.0f} ms ({one / ours:.1f}x faster; "
          f"joints differ by {dq:.1e} rad)")


def batched_fk(arm, q, repeat):
    """FK of a whole joint trajectory: batched on the compiled chain (what ``tcp_residuals``
    checks every controller sample with) against PyBullet's FK sample by sample."""
    kin = _Kinematics(arm)
    loop, _ = best_of(repeat, lambda: [kin.pose(x) for x in q])
    batch, _ = best_of(repeat, lambda: kin.poses(q))
    print(f"FK of {len(q)} samples: PyBullet one by one {1e3 * loop:.1f} ms, batched "
          f"{1e3 * batch:.1f} ms ({loop / batch:.1f}x faster)")


def fk_routing(world, arm, repeat, calls=20000):
    """One FK call of the IK (and its Jacobian) on the URDF's compiled chain, against PyBullet's
    FK called directly and through World's mm methods."""
    kin = _Kinematics(arm)
    q = arm.joints()
    body, joints, tool = arm.body, arm.joint_indices, [arm.tool_index]
    q1 = q[None]

    def compiled():
        for _ in range(calls):
            kin.fk(q1)

    def direct():
        for _ in range(calls):
            kin.pose(q)

    def through_world():
        for _ in range(calls):
            world.set_joint_positions(body, joints, q)
            p, r = world.link_poses(body, tool)
            p * M_PER_MM  # the solver works in m

    wall_c, _ = best_of(repeat, compiled)
    wall_d, _ = best_of(repeat, direct)
    wall_w, _ = best_of(repeat, through_world)
    c_us, d_us, w_us = (1e6 * w / calls for w in (wall_c, wall_d, wall_w))
    print(f"IK's FK call: compiled chain with its Jacobian {c_us:.2f} us; PyBullet's FK alone "
          f"{d_us:.2f} us direct ({d_us / c_us:.1f}x), {w_us:.2f} us through World ({w_us / c_us:.1f}x)")


def around_the_ik(world, arm, pos, rot, jt, ik_wall, repeat):
    """The start search, the collision check and the torque check, against the DLS IK's time."""
    import trimesh

    belt = world.add_box((2000.0, 400.0, 100.0), (300.0, 0.0, -50.0))
    block = trimesh.creation.box(extents=(290.0, 105.0, 25.0))  # the sole's size, 25 mm high
    sole = surface_points(block.vertices + [800.0, 0.0, 12.5], block.faces)
    scene = Clearances(arm, {"stand": arm.mount, "belt": belt}, parts={"sole": sole},
                       mount="stand")
    wall_s, _ = best_of(repeat, lambda: find_start(arm, pos, rot, clearances=scene))
    wall_c, cl = best_of(repeat, lambda: check_path(scene, jt.q_rad))
    wall_t, _ = best_of(repeat, lambda: torque_demand(arm, jt))
    print(f"start search     : {wall_s:.3f} s ({wall_s / ik_wall:.2f}x the DLS IK)")
    print(f"collision check  : {wall_c:.3f} s ({wall_c / ik_wall:.2f}x the DLS IK; "
          f"{len(cl.samples)} of {len(jt.t_s)} samples, {len(sole)} points on the block)")
    print(f"torque check     : {wall_t:.3f} s ({wall_t / ik_wall:.2f}x the DLS IK)")
    world.remove(belt)


if __name__ == "__main__":
    raise SystemExit(main())
