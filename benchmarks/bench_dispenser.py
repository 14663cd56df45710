"""Benchmark of the glue dispenser: swept rays against sphere bodies, and where the time goes.

One run measures, on a ~710 mm rim traversed at 100 mm/s with the default glue (150 mm^3/s in
0.1 mm^3 droplets, 1 kHz steps):

1. the swept-ray dispenser under a kinematic nozzle: droplets per second of wall time, real-time
   factor, and the split of its time (emission, integration, ray test, bookkeeping);
2. the ray test itself on the batches of that run, replayed three ways: ``World.ray_test``, the
   conversion proposed for ``cell/world.py`` (:func:`ray_test_hits_only`) and bare
   ``rayTestBatch`` (the floor);
3. the baseline: the same flow as PyBullet sphere bodies for a short burst (droplets/s and how
   many tunnel through the sole);
4. the project's arm at 1 kHz along the rim, without glue and with the dispenser on its
   execution hook: as is, with the proposed ``World.ray_test``, and with rays every second step
   (``GlueConfig.ray_interval_steps=2``); skipped if ``cell.robot`` cannot run here.

All figures are ratios against baselines measured in the same process; the machine is shared, so
absolute times are noisy.

Run: ``.venv/bin/python benchmarks/bench_dispenser.py [--burst-s 0.3]``
"""

from __future__ import annotations

import argparse
import functools
import math
import time

import numpy as np
import pybullet as pb
import trimesh

from cell.dispenser import Dispenser, GlueConfig
from cell.errors import InputError, SimulationError
from cell.world import _RAY_CHUNK, M_PER_MM, RayHits, World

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


def ray_test_hits_only(world: World, from_mm: np.ndarray, to_mm_: np.ndarray, *,
                       threads: int = 0) -> RayHits:
    """The body proposed for ``World.ray_test``: the same results, but only the rays that hit
    are unpacked (most droplet rays hit nothing) and fewer temporary arrays are made."""
    a = np.multiply(from_mm, M_PER_MM, dtype=float).reshape(-1, 3)
    b = np.multiply(to_mm_, M_PER_MM, dtype=float).reshape(-1, 3)
    if a.shape != b.shape:
        raise InputError(f"ray starts {a.shape} and ends {b.shape} differ in shape")
    n = len(a)
    res = []
    for s in range(0, n, _RAY_CHUNK):
        res += pb.rayTestBatch(a[s:s + _RAY_CHUNK], b[s:s + _RAY_CHUNK], numThreads=threads,
                               physicsClientId=world.client)
    if len(res) != n:
        raise SimulationError(f"rayTestBatch returned {len(res)} results for {n} rays")
    body = np.array([r[0] for r in res], dtype=np.int64).reshape(n)
    link = np.full(n, -1, dtype=np.int64)
    frac = np.ones(n)
    nrm = np.zeros((n, 3))
    hit = np.flatnonzero(body >= 0)
    if hit.size:  # only the rays that hit carry data worth converting
        rows = [res[i] for i in hit.tolist()]
        link[hit] = [r[1] for r in rows]
        frac[hit] = [r[2] for r in rows]
        b[hit] = [r[3] for r in rows]
        nrm[hit] = [r[4] for r in rows]
    b /= M_PER_MM  # misses keep the ray end, as World.ray_test does
    return RayHits(body, link, frac, b, nrm)


def run_kinematic(t, pos, vel, *, record=False):
    """The dispenser under a kinematic nozzle along the samples; returns (dispenser, deposit,
    loop wall s, recorded ray batches)."""
    batches = []
    with World() as world:
        slab, _ = add_cell(world)
        disp = Dispenser(world, GlueConfig(), target_bodies=[slab], rng=np.random.default_rng(1),
                         duration_s=float(t[-1]))
        if record:
            plain = world.ray_test

            def recording(a, b, **kw):
                batches.append((a.copy(), b.copy()))
                return plain(a, b, **kw)

            world.ray_test = recording
        down = np.array([0.0, 0.0, -1.0])
        nozzle = pos + [0.0, 0.0, STANDOFF_MM]
        start = time.perf_counter()
        for k in range(len(t)):
            disp.step(t[k], nozzle[k], down, vel[k])
        wall = time.perf_counter() - start
        dep = disp.finish()
        if record:  # stop recording, then replay the batches in this world, three ways
            del world.ray_test
            batches = replay(world, batches)
    return disp, dep, wall, batches


def replay(world, batches, repeat=3):
    """Best-of-``repeat`` wall time of the recorded ray batches through World.ray_test, the
    proposed conversion and bare rayTestBatch; checks the first two agree."""
    for a, b in batches[:: max(1, len(batches) // 200)]:
        h1, h2 = world.ray_test(a, b, threads=1), ray_test_hits_only(world, a, b, threads=1)
        for f in ("body", "link", "fraction", "position", "normal"):
            if not np.array_equal(getattr(h1, f), getattr(h2, f)):
                raise AssertionError(f"the proposed ray_test differs in '{f}'")
    ways = {
        "World.ray_test": lambda a, b: world.ray_test(a, b, threads=1),
        "proposed hits-only": lambda a, b: ray_test_hits_only(world, a, b, threads=1),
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


def arm_with_glue(loop, speed=SPEED_MM_S):
    """The project's arm along the rim at the station, at 1 kHz: (rtf without glue, rtf with,
    droplets, missed fraction, ik s, tracking error max mm) or the reason it could not run."""
    try:
        from cell.robot import CellLayout, execute, load_station, nozzle_down, solve_ik
    except ImportError as exc:
        return f"cell.robot not importable ({exc})"
    layout = CellLayout()
    t, pos, _, _ = sample(loop + [0.0, 0.0, STANDOFF_MM], speed)
    p_w, r_w = layout.sole_to_world(pos, nozzle_down(len(pos)))
    with World() as world:
        slab, _ = add_cell(world, origin=(layout.station_x_mm, 0.0, 0.0))
        arm = load_station(world)
        start = time.perf_counter()
        jt = solve_ik(arm, p_w, r_w, t_s=t - t[0])
        ik_s = time.perf_counter() - start
        bare = execute(world, arm, jt)
        disp = Dispenser(world, GlueConfig(), target_bodies=[slab], rng=np.random.default_rng(2),
                         duration_s=float(t[-1]))
        glued = execute(world, arm, jt, on_step=disp.on_step)
        dep = disp.finish()
        # the same with the conversion proposed for World.ray_test
        world.ray_test = functools.partial(ray_test_hits_only, world)
        fast = Dispenser(world, GlueConfig(), target_bodies=[slab], rng=np.random.default_rng(2))
        proposed = execute(world, arm, jt, on_step=fast.on_step)
        del world.ray_test
        if fast.finish().emitted_count != dep.emitted_count:
            raise AssertionError("the proposed ray_test changed the deposit")
        # rays every other step
        every2 = Dispenser(world, GlueConfig(ray_interval_steps=2), target_bodies=[slab],
                           rng=np.random.default_rng(2))
        coarse = execute(world, arm, jt, on_step=every2.on_step)
        dep2 = every2.finish()
    return (bare.real_time_factor, glued.real_time_factor, dep.emitted_count,
            dep.missed_fraction, ik_s, glued.error_max_mm, glued.wall_s, disp.timing,
            proposed.real_time_factor, coarse.real_time_factor, dep2.missed_fraction)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--burst-s", type=float, default=0.3,
                        help="duration of the sphere-body baseline burst [s] (default 0.3)")
    parser.add_argument("--no-arm", action="store_true", help="skip the arm part")
    args = parser.parse_args(argv)

    loop = rim()
    t, pos, vel, length = sample(loop)
    sim_s = float(t[-1])
    print(f"rim {length:.0f} mm at {SPEED_MM_S:.0f} mm/s: {sim_s:.2f} s simulated, "
          f"{len(t)} steps of 1 ms, default glue "
          f"({GlueConfig().flow_mm3_s:g} mm^3/s, {GlueConfig().droplet_volume_mm3:g} mm^3)\n")

    run_kinematic(t[:50], pos[:50], vel[:50])  # load the compiled kernels before timing
    disp, dep, wall, _ = run_kinematic(t, pos, vel)
    tm = disp.timing
    rate = dep.emitted_count / wall
    print("1. swept rays, kinematic nozzle")
    print(f"   {dep.emitted_count} droplets, {dep.landed_count} landed, missed "
          f"{100 * dep.missed_fraction:.2f} %; wall {wall:.3f} s: {rate:,.0f} droplets/s of wall "
          f"time, {sim_s / wall:.1f}x real time, {tm.rays / tm.steps:.1f} rays per step")
    per = 1e6 / len(t)
    caller = wall - tm.total_s
    for name, value in (("emission (+ input checks)", tm.emit_s),
                        ("integration", tm.integrate_s), ("ray test (World.ray_test)",
                                                          tm.ray_test_s),
                        ("bookkeeping (landing, body frames)", tm.bookkeeping_s),
                        ("the caller's loop", caller)):
        print(f"   {name:36s} {value * per:6.1f} us/step  {100 * value / wall:5.1f} %")

    _, _, _, replays = run_kinematic(t, pos, vel, record=True)
    world_s = replays["World.ray_test"]
    print("\n2. the ray test on the same batches (best of 3 replays)")
    for name, value in replays.items():
        print(f"   {name:22s} {value * per:6.1f} us/step  {world_s / value:4.2f}x faster than "
              f"World.ray_test")
    conv = 1 - replays["bare rayTestBatch"] / world_s
    print(f"   conversion of the results: {100 * conv:.0f} % of World.ray_test")

    n, sp_wall, on_slab, tunnelled = sphere_burst(args.burst_s)
    sp_rate = n / sp_wall
    print(f"\n3. baseline: sphere bodies, {args.burst_s:g} s burst")
    print(f"   {n} droplets in {sp_wall:.3f} s wall: {sp_rate:,.0f} droplets/s "
          f"({args.burst_s + 0.1:.1f} s simulated: {(args.burst_s + 0.1) / sp_wall:.2f}x real "
          f"time); {on_slab} on or above the slab's top, {tunnelled} tunnelled below it")
    print(f"   swept rays: {rate / sp_rate:.1f}x the droplets per second of sphere bodies")

    if not args.no_arm:
        print("\n4. the project's arm at 1 kHz along the rim at the station")
        res = arm_with_glue(loop)
        if isinstance(res, str):
            print(f"   skipped: {res}")
        else:
            rtf_bare, rtf_glue, n, missed, ik_s, err, g_wall, gtm, rtf_prop, rtf2, missed2 = res
            print(f"   IK {ik_s:.2f} s (not in the figures below); tracking error max "
                  f"{err:.3f} mm")
            print(f"   arm alone        {rtf_bare:5.1f}x real time")
            print(f"   arm + glue       {rtf_glue:5.1f}x real time, {n} droplets "
                  f"({n / g_wall:,.0f} droplets/s of wall time), missed {100 * missed:.2f} %")
            print(f"   glue's share of the wall time: {100 * gtm.total_s / g_wall:.0f} % "
                  f"(ray test {100 * gtm.ray_test_s / g_wall:.0f} %)")
            print(f"   arm + glue, proposed World.ray_test:        {rtf_prop:5.1f}x real time")
            print(f"   arm + glue, rays every 2nd step (option):   {rtf2:5.1f}x real time, "
                  f"missed {100 * missed2:.2f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
