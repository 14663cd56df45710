"""Benchmark of the glue dispenser: swept rays against sphere bodies, and the real cell's speed.

One run measures:

1. the swept-ray dispenser under a kinematic nozzle on a box sole, along a ~710 mm rim at
   100 mm/s with the default glue (150 mm^3/s in 0.1 mm^3 droplets, 1 kHz steps): droplets per
   second of wall time, real-time factor, and the split of its time (emission, integration, ray
   test, bookkeeping); and the emission's cost with the ``realistic`` dispensing physics (valve
   delays, flow lag, blob) against the ``ideal`` default, runs interleaved;
2. the ray test itself on the batches of that run, replayed through ``World.ray_first_hits``
   (what the dispenser calls), ``World.ray_test`` and bare
   ``rayTestBatch`` (the floor: what is left is the conversion of the results);
3. the baseline: the same flow as PyBullet sphere bodies for a short burst (droplets/s and how
   many tunnel through the sole);
4. issue 5's speed figure in the world :func:`cell.cellrun.run_cell` builds (belt, the default
   left sole's 61 k-triangle mesh at the station, stand and arm, the arm's contacts with sole and
   belt disabled): a constant-speed plan at 100 mm/s through the sole's glue path (85 knots,
   nozzle frames from the knot normals, 5 mm standoff), IK, then ``execute`` at 1 kHz bare, with
   the speed-synchronised dispenser on its hook, and with rays every second step; and the same
   in a second world where the arm's contacts are left on. All on one thread. Per variant:
   real-time factor, droplets/s of wall time and the per-step split: ``stepSimulation``,
   ``rayTestBatch``, the rest of ``World.ray_first_hits`` (its conversion), the rest of the dispenser,
   the rest of ``execute``'s loop (the first two timed by wrapping pybullet's functions).

Every figure is a median of ``--repeat`` interleaved runs, or a ratio against a baseline
measured in the same process; the machine is shared, so absolute times are noisy.

Run: ``.venv/bin/python benchmarks/bench_dispenser.py [--burst-s 0.3] [--repeat 3] [--no-arm]``
"""

from __future__ import annotations

import argparse
import math
import statistics
import time
from unittest import mock

import numpy as np
import pybullet as pb
import trimesh

import cell.world
from cell.conveyor import Conveyor, SolePose
from cell.dispenser import Dispenser, GlueConfig
from cell.execute import execute
from cell.ik import solve_ik
from cell.planner import plan
from cell.sole import SoleSpec, make_sole
from cell.station import CellLayout, load_station
from cell.toolframes import offset_along_tool, tool_rotations
from cell.world import M_PER_MM, World

SLAB = (330.0, 140.0, 25.0)  # a box sole around the rim; its top at z = 25 mm
STANDOFF_MM = 10.0
SPEED_MM_S = 100.0


def rim(a=145.0, b=52.5, p=4.0, n=4000):
    """The rim: a superellipse |x/a|^p + |y/b|^p = 1 on the slab's top, counter-clockwise from
    the heel; (n, 3) points in the sole frame, mm (about 710 mm long)."""
    th = np.linspace(0.0, 2 * np.pi, n, endpoint=False) + np.pi
    c, s = np.cos(th), np.sin(th)
    return np.column_stack([a * np.sign(c) * np.abs(c) ** (2 / p),
                            b * np.sign(s) * np.abs(s) ** (2 / p), np.full(n, SLAB[2])])


def sample(loop, speed=SPEED_MM_S, dt=1e-3):
    """The loop at constant speed, one sample per step: t (N,), positions (N, 3), velocities."""
    closed = np.vstack([loop, loop[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    t = np.arange(1, int(s[-1] / speed / dt) + 1) * dt
    d = speed * t
    pos = np.column_stack([np.interp(d, s, closed[:, k]) for k in range(3)])
    vel = np.gradient(pos, dt, axis=0)
    return t, pos, vel, float(s[-1])


def add_cell(world, origin=(0.0, 0.0, 0.0)):
    """The slab (the sole) at ``origin`` and a belt under it; returns (slab id, belt id)."""
    box = trimesh.creation.box(SLAB)
    slab = world.add_mesh(box.vertices, box.faces,
                          position_mm=np.add(origin, (0.0, 0.0, SLAB[2] / 2)))
    belt = trimesh.creation.box((3000.0, 600.0, 5.0))
    belt_id = world.add_mesh(belt.vertices, belt.faces,
                             position_mm=np.add(origin, (0.0, 0.0, -2.5)))
    return slab, belt_id


def run_kinematic(t, pos, vel, *, record=False, glue=None):
    """The dispenser under a kinematic nozzle along the samples (``glue``: its settings, default
    ``GlueConfig()``); returns (dispenser, deposit, loop wall s, replay times of the recorded ray
    batches)."""
    batches = []
    with World() as world:
        slab, _ = add_cell(world)
        disp = Dispenser(world, glue or GlueConfig(), target_bodies=[slab],
                         rng=np.random.default_rng(1), duration_s=float(t[-1]))
        if record:
            plain = world.ray_first_hits

            def recording(a, b, **kw):
                batches.append((a.copy(), b.copy()))
                return plain(a, b, **kw)

            world.ray_first_hits = recording
        down = np.array([0.0, 0.0, -1.0])
        nozzle = pos + [0.0, 0.0, STANDOFF_MM]
        start = time.perf_counter()
        for k in range(len(t)):
            disp.step(t[k], nozzle[k], down, vel[k])
        wall = time.perf_counter() - start
        dep = disp.finish()
        if record:  # stop recording, then replay the batches in this world, three ways
            del world.ray_first_hits
        replays = replay(world, batches) if record else {}
    return disp, dep, wall, replays


def replay(world, batches, repeat=3):
    """Best-of-``repeat`` wall time of the recorded ray batches through World.ray_first_hits
    (what the dispenser calls), World.ray_test (every result field) and bare rayTestBatch."""
    ways = {
        "World.ray_first_hits": lambda a, b: world.ray_first_hits(a, b, threads=1),
        "World.ray_test": lambda a, b: world.ray_test(a, b, threads=1),
        "bare rayTestBatch": lambda a, b: pb.rayTestBatch(a * M_PER_MM, b * M_PER_MM, numThreads=1,
                                                          physicsClientId=world.client),
    }
    out = {}
    for name, f in ways.items():
        best = math.inf
        for _ in range(repeat):
            start = time.perf_counter()
            for a, b in batches:
                f(a, b)
            best = min(best, time.perf_counter() - start)
        out[name] = best
    return out


def sphere_burst(duration_s):
    """The baseline: droplets as PyBullet sphere bodies (one per droplet) from a nozzle moving at
    100 mm/s, 1 kHz; returns (droplets, wall s, on the slab, tunnelled below its top)."""
    cfg = GlueConfig()
    with World() as world:
        c = world.client
        slab, _ = add_cell(world)
        radius_m = (3 * cfg.droplet_volume_mm3 / (4 * math.pi)) ** (1 / 3) * M_PER_MM
        shape = pb.createCollisionShape(pb.GEOM_SPHERE, radius=radius_m, physicsClientId=c)
        mass = 1.1e-6 * cfg.droplet_volume_mm3  # kg: 1.1 g/cm^3
        rate = cfg.flow_mm3_s / cfg.droplet_volume_mm3
        bodies, acc, dt = [], 0.0, world.timestep_s
        start = time.perf_counter()
        n_steps = int(duration_s / dt)
        for k in range(n_steps + 100):  # the burst, then 0.1 s to settle
            if k < n_steps:
                acc += rate * dt
                x = -100.0 + SPEED_MM_S * k * dt
                while acc >= 1.0 - 1e-9:
                    acc -= 1.0
                    b = pb.createMultiBody(mass, shape, -1,
                                           [x * M_PER_MM, 0.0,
                                            (SLAB[2] + STANDOFF_MM) * M_PER_MM],
                                           physicsClientId=c)
                    pb.resetBaseVelocity(b, [SPEED_MM_S * M_PER_MM, 0.0,
                                             -cfg.exit_speed_mm_s * M_PER_MM],
                                         physicsClientId=c)
                    bodies.append(b)
            pb.stepSimulation(physicsClientId=c)
        wall = time.perf_counter() - start
        z = np.array([world.pose(b)[0][2] for b in bodies])
        return len(bodies), wall, int(np.sum(z >= SLAB[2] - 0.5)), int(np.sum(z < SLAB[2] - 0.5))


class _Timed:
    """``pybullet`` as :mod:`cell.world` (whose loop ``execute`` runs) sees it, with the wall time of
    ``stepSimulation`` and of ``rayTestBatch`` summed (each call gains well under 1 us)."""

    def __init__(self):
        self.step_s = self.rays_s = 0.0

    def __getattr__(self, name):
        return getattr(pb, name)

    def stepSimulation(self, **kw):  # noqa: N802 - pybullet's names
        t0 = time.perf_counter()
        pb.stepSimulation(**kw)
        self.step_s += time.perf_counter() - t0

    def rayTestBatch(self, *args, **kw):  # noqa: N802
        t0 = time.perf_counter()
        out = pb.rayTestBatch(*args, **kw)
        self.rays_s += time.perf_counter() - t0
        return out


def build_cell(sole, *, arm_contacts=False):
    """The world :func:`cell.cellrun.run_cell` glues in: belt, the sole (default pose) moved to
    the station, stand and arm; the arm's contacts with sole and belt disabled as run_cell does
    unless ``arm_contacts``. Returns (world, arm, sole body)."""
    world = World()
    belt = Conveyor(world)
    body = belt.place(sole, SolePose())
    belt.move_to(CellLayout().station_x_mm)
    arm = load_station(world, CellLayout())
    if not arm_contacts:
        for other in (body, belt.body):
            world.disable_collisions(arm.body, other)
    return world, arm, body


def glue_plan(sole, arm, n_knots=85, standoff_mm=5.0):
    """run_cell's plan on the sole's true glue path: ``n_knots`` at equal arc length carried to
    the station, constant speed, nozzle frames from the knot normals, TCP ``standoff_mm`` back
    along the nozzle axis; returns (joint trajectory, path length mm, IK wall s)."""
    gp = sole.glue_path
    closed = np.vstack([gp, gp[:1]])
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(closed, axis=0), axis=1))])
    idx = np.searchsorted(s, np.arange(n_knots) * s[-1] / n_knots)
    tangents = np.roll(gp, -1, axis=0)[idx] - np.roll(gp, 1, axis=0)[idx]
    traj = plan(CellLayout().sole_to_world(gp[idx]), beta=1.0, v_max=500.0, a_max=2000.0,
                timing="constant-speed", closed=True, speed=SPEED_MM_S)
    t = traj.times(1000.0)
    rot = tool_rotations(sole.glue_normal[idx], tangents, traj.knot_phase(t))
    tcp = offset_along_tool(traj.sample(t)[0], rot, standoff_mm)
    start = time.perf_counter()
    jt = solve_ik(arm, tcp, rot, t_s=t)
    return jt, traj.arc_length(), time.perf_counter() - start


def run_arm(world, arm, body, jt, length_mm, glue, seed):
    """``execute`` of ``jt`` with the dispenser on its hook (none if ``glue`` is None): rtf,
    droplets/s of wall time, missed fraction, tracking error max and the split per step in us
    (stepSimulation; the ray test: rayTestBatch and World.ray_first_hits' conversion; the rest of
    the glue; the rest of the execution loop)."""
    disp = None if glue is None else Dispenser(world, glue, target_bodies=[body],
                                               rng=np.random.default_rng(seed),
                                               duration_s=jt.duration, path_length_mm=length_mm)
    timed = _Timed()
    with mock.patch.object(cell.world, "pb", timed):
        log = execute(world, arm, jt, on_step=None if disp is None else disp.on_step)
    per = 1e6 / len(log.t_s)
    tm = disp.timing if disp is not None else None
    glue_s = tm.total_s if tm else 0.0
    row = {"rtf": log.real_time_factor, "err": log.error_max_mm, "step": timed.step_s * per,
           "loop": (log.wall_s - timed.step_s - glue_s) * per}
    if disp is not None:
        dep = disp.finish()
        row.update(rate=dep.emitted_count / log.wall_s, n=dep.emitted_count,
                   missed=dep.missed_fraction, bullet=timed.rays_s * per,
                   convert=(tm.ray_test_s - timed.rays_s) * per,
                   ray_share=tm.ray_test_s / log.wall_s, rays=tm.rays / len(log.t_s),
                   glue=(glue_s - tm.ray_test_s) * per)
    return row


def real_cell(repeat):
    """Part 4: the variants, interleaved ``repeat`` times; returns ({name: median row}, facts)."""
    sole = make_sole(SoleSpec(side="left"), margin_mm=3.0)
    cells = {False: build_cell(sole), True: build_cell(sole, arm_contacts=True)}
    try:
        world, arm, body = cells[False]
        jt, length, ik_s = glue_plan(sole, arm)
        glue = GlueConfig(flow_mode="speed-synchronised")
        variants = {
            "arm alone": (False, None),
            "arm + glue": (False, glue),
            "arm + glue, rays every 2nd step": (False, GlueConfig(flow_mode="speed-synchronised",
                                                                  ray_interval_steps=2)),
            "arm alone, arm contacts on": (True, None),
            "arm + glue, arm contacts on": (True, glue),
        }
        rows = {name: [] for name in variants}
        for k in range(repeat):
            for name, (contacts, g) in variants.items():
                w, a, b = cells[contacts]
                rows[name].append(run_arm(w, a, b, jt, length, g, seed=k))
    finally:
        for w, _, _ in cells.values():
            w.close()
    med = {name: {key: statistics.median(r[key] for r in rs) for key in rs[0]}
           for name, rs in rows.items()}
    return med, {"length": length, "sim_s": jt.duration, "ik_s": ik_s,
                 "faces": len(sole.faces)}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--burst-s", type=float, default=0.3,
                        help="duration of the sphere-body baseline burst [s] (default 0.3)")
    parser.add_argument("--repeat", type=int, default=3,
                        help="runs of parts 1 and 4 whose median is printed (default 3)")
    parser.add_argument("--no-arm", action="store_true", help="skip the real cell (part 4)")
    args = parser.parse_args(argv)
    if args.repeat < 1:
        parser.error("--repeat must be >= 1")

    loop = rim()
    t, pos, vel, length = sample(loop)
    sim_s = float(t[-1])
    print(f"rim {length:.0f} mm at {SPEED_MM_S:.0f} mm/s: {sim_s:.2f} s simulated, "
          f"{len(t)} steps of 1 ms, default glue "
          f"({GlueConfig().flow_mm3_s:g} mm^3/s, {GlueConfig().droplet_volume_mm3:g} mm^3)\n")

    run_kinematic(t[:50], pos[:50], vel[:50])  # load the compiled kernels before timing
    runs = sorted((run_kinematic(t, pos, vel) for _ in range(args.repeat)), key=lambda r: r[2])
    disp, dep, wall, _ = runs[len(runs) // 2]
    tm = disp.timing
    rate = dep.emitted_count / wall
    print(f"1. swept rays, kinematic nozzle (the run of median wall time of {args.repeat})")
    print(f"   {dep.emitted_count} droplets, {dep.landed_count} landed, missed "
          f"{100 * dep.missed_fraction:.2f} %; wall {wall:.3f} s: {rate:,.0f} droplets/s of wall "
          f"time, {sim_s / wall:.1f}x real time, {tm.rays / tm.steps:.1f} rays per step")
    per = 1e6 / len(t)
    caller = wall - tm.total_s
    for name, value in (("emission (+ input checks)", tm.emit_s),
                        ("integration", tm.integrate_s), ("ray test (World.ray_first_hits)",
                                                          tm.ray_test_s),
                        ("bookkeeping (landing, body frames)", tm.bookkeeping_s),
                        ("the caller's loop", caller)):
        print(f"   {name:36s} {value * per:6.1f} us/step  {100 * value / wall:5.1f} %")
    real = GlueConfig().with_preset("realistic")
    pairs = [(run_kinematic(t, pos, vel)[0].timing.emit_s,
              run_kinematic(t, pos, vel, glue=real)[0].timing.emit_s) for _ in range(args.repeat)]
    ideal_s, real_s = (statistics.median(p[i] for p in pairs) for i in (0, 1))
    print(f"   emission with the realistic dispensing physics: {real_s * per:.1f} us/step, "
          f"{real_s / ideal_s:.2f}x the ideal's {ideal_s * per:.1f} (medians of {args.repeat} "
          "interleaved pairs)")

    _, _, _, replays = run_kinematic(t, pos, vel, record=True)
    world_s = replays["World.ray_first_hits"]
    print("\n2. the ray test on the same batches (best of 3 replays)")
    for name, value in replays.items():
        print(f"   {name:22s} {value * per:6.1f} us/step  {world_s / value:4.2f}x faster than "
              f"World.ray_first_hits")
    conv = 1 - replays["bare rayTestBatch"] / world_s
    print(f"   conversion of the results: {100 * conv:.0f} % of World.ray_first_hits; "
          f"ray_first_hits is {replays['World.ray_test'] / world_s:.2f}x faster than ray_test")

    n, sp_wall, on_slab, tunnelled = sphere_burst(args.burst_s)
    sp_rate = n / sp_wall
    print(f"\n3. baseline: sphere bodies, {args.burst_s:g} s burst")
    print(f"   {n} droplets in {sp_wall:.3f} s wall: {sp_rate:,.0f} droplets/s "
          f"({args.burst_s + 0.1:.1f} s simulated: {(args.burst_s + 0.1) / sp_wall:.2f}x real "
          f"time); {on_slab} on or above the slab's top, {tunnelled} tunnelled below it")
    print(f"   swept rays: {rate / sp_rate:.1f}x the droplets per second of sphere bodies")

    if not args.no_arm:
        med, f = real_cell(args.repeat)
        print(f"\n4. the real cell (run_cell's world, sole of {f['faces']} triangles): glue path "
              f"{f['length']:.0f} mm at {SPEED_MM_S:.0f} mm/s, {f['sim_s']:.2f} s at 1 kHz, "
              f"speed-synchronised glue, one thread; IK {f['ik_s']:.2f} s (not below); medians "
              f"of {args.repeat} interleaved runs")
        print(f"   {'':34s} {'real time':>9s} {'droplets/s':>10s} {'missed':>7s} | us per step: "
              f"{'step':>6s} {'rays':>5s} {'conv':>5s} {'glue':>5s} {'loop':>5s}")
        for name, r in med.items():
            glued = "rate" in r
            print(f"   {name:34s} {r['rtf']:8.1f}x "
                  + (f"{r['rate']:10,.0f} {100 * r['missed']:6.2f}% |" if glued else
                     f"{'-':>10s} {'-':>7s} |")
                  + f" {'':12s} {r['step']:6.1f} "
                  + (f"{r['bullet']:5.1f} {r['convert']:5.1f} {r['glue']:5.1f}" if glued
                     else f"{'-':>5s} {'-':>5s} {'-':>5s}")
                  + f" {r['loop']:5.1f}")
        print("   (step = stepSimulation, rays = rayTestBatch, conv = the rest of World.ray_first_hits, "
              "glue = the rest of the dispenser, loop = the rest of execute's loop)")
        bare, glued, every2 = med["arm alone"], med["arm + glue"], med["arm + glue, rays every 2nd step"]
        on_bare, on_glued = med["arm alone, arm contacts on"], med["arm + glue, arm contacts on"]
        print(f"   glue costs {bare['rtf'] / glued['rtf']:.2f}x the wall time of the arm alone; "
              f"the ray test is {100 * glued['ray_share']:.0f} % of the glued "
              f"run's wall time; tracking error max {glued['err']:.3f} mm")
        print(f"   the ray test: {glued['rays']:.1f} rays per step, "
              f"{glued['bullet'] / glued['rays']:.2f} us a ray in rayTestBatch; World.ray_first_hits' "
              f"conversion is {100 * glued['convert'] / (glued['convert'] + glued['bullet']):.0f} "
              f"% of it")
        print(f"   rays every 2nd step: {every2['rtf'] / glued['rtf']:.2f}x the real-time factor "
              f"of every step")
        print(f"   arm contacts on: stepSimulation {on_bare['step'] / bare['step']:.1f}x slower, "
              f"arm alone {bare['rtf'] / on_bare['rtf']:.1f}x and arm + glue "
              f"{glued['rtf'] / on_glued['rtf']:.1f}x the wall time of contacts disabled")
        ok = glued["rtf"] >= 10 and glued["rate"] >= 10_000
        print(f"   issue 5 (>= 10x real time and >= 10 k droplets/s of wall time, arm at 1 kHz, "
              f"one core): {'met' if ok else 'NOT met'} ({glued['rtf']:.1f}x, "
              f"{glued['rate']:,.0f} droplets/s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
