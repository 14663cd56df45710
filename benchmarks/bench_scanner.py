"""Benchmark: a full default scan of the default sole, both ray casters side by side.

For each caster (open3d RaycastingScene, PyBullet rayTestBatch) and 1 and 2 threads: wall and CPU
time of one full default scan (~1300 rays x ~1500 profiles, plus the camera rays), the time
spent inside the caster, and rays per second, each also as a ratio to the open3d one-thread run
measured in the same process (the machine is shared: absolute times are noisy, best of --repeat).
Then where PyBullet's time goes: ``rayTestBatch`` itself against ``World.ray_test``'s conversion
of its result tuples into arrays, on one chunk of the scan's rays.

Issue target: a full default scan in <= 1 s on one core, <= 0.6 s on two.

Run:  .venv/bin/python benchmarks/bench_scanner.py [--repeat 3] [--quick]
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from dataclasses import replace

import numpy as np


def _instrument(cls, acc):
    """Wrap a caster class's two methods to add up their time and ray count into ``acc``."""
    for name in ("first_hits", "occluded"):
        original = getattr(cls, name)

        def timed(self, rays, _f=original):
            t = time.perf_counter()
            out = _f(self, rays)
            acc["s"] += time.perf_counter() - t
            acc["rays"] += len(rays)
            return out

        setattr(cls, name, timed)


def _best(fn, repeat):
    best = None
    for _ in range(repeat):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        run = (time.perf_counter() - t, time.process_time() - c, out)
        best = run if best is None or run[0] < best[0] else best
    return best


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="runs per open3d case (best kept)")
    parser.add_argument("--pybullet-repeat", type=int, default=1, help="runs per PyBullet case")
    parser.add_argument("--quick", action="store_true", help="coarse scans (a smoke run)")
    args = parser.parse_args(argv)

    import open3d  # noqa: F401  (import once, outside the timings)
    import pybullet as pb

    import cell.scanner as scanner
    from cell.conveyor import Conveyor
    from cell.sole import make_sole
    from cell.world import World, to_m

    sole = make_sole()
    base = scanner.ScannerConfig()
    if args.quick:
        base = replace(base, spacing_mm=1.0, rate_hz=100.0)
    acc = {"s": 0.0, "rays": 0}
    _instrument(scanner._Open3dCaster, acc)
    _instrument(scanner._PybulletCaster, acc)
    rng = np.random.default_rng(0)
    scanner.scan(sole, scanner=replace(base, spacing_mm=4.0, rate_hz=20.0), rng=rng)  # warm-up

    print(f"default sole: {len(sole.faces)} triangles; scanner: {base.n_rays} rays/profile, "
          f"line spacing {100.0 / base.rate_hz:.2f} mm")
    print(f"{'caster':9} {'threads':>7} {'wall s':>8} {'cpu s':>7} {'cast s':>7} {'rays':>9} "
          f"{'Mrays/s scan':>12} {'Mrays/s cast':>12} {'wall vs o3d/1':>13}")
    rows = {}
    for caster in ("open3d", "pybullet"):
        for threads in (1, 2):
            cfg = replace(base, caster=caster, threads=threads)

            def run(cfg=cfg):
                acc.update(s=0.0, rays=0)
                s = scanner.scan(sole, scanner=cfg, rng=np.random.default_rng(0))
                return s, dict(acc)

            n = args.repeat if caster == "open3d" else args.pybullet_repeat
            wall, cpu, (s, cast) = _best(run, max(1, n))
            rows[caster, threads] = wall
            ratio = wall / rows["open3d", 1]
            print(f"{caster:9} {threads:>7} {wall:8.3f} {cpu:7.3f} {cast['s']:7.3f} "
                  f"{s.rays_cast:9d} {s.rays_cast / wall / 1e6:12.2f} "
                  f"{cast['rays'] / cast['s'] / 1e6:12.2f} {ratio:13.2f}")
    o1, o2 = rows["open3d", 1], rows["open3d", 2]
    print(f"open3d vs pybullet, whole scan: {rows['pybullet', 1] / o1:.1f}x faster on 1 thread, "
          f"{rows['pybullet', 2] / o2:.1f}x on 2; open3d 2 threads / 1 thread: {o2 / o1:.2f}")
    if not args.quick:
        print(f"target <= 1 s on one core: {'met' if o1 <= 1.0 else 'NOT met'} ({o1:.2f} s); "
              f"<= 0.6 s on two: {'met' if o2 <= 0.6 else 'NOT met'} ({o2:.2f} s)")

    # PyBullet: the call itself vs turning its tuples into arrays (World.ray_test's loop).
    with World() as world:
        Conveyor(world).place(sole)
        per = (pb.MAX_RAY_INTERSECTION_BATCH_SIZE - 1) // base.n_rays
        a = np.zeros((per * base.n_rays, 3))
        a[:, 0] = np.repeat(np.linspace(-100, 100, per), base.n_rays)
        a[:, 2] = base.stand_off_mm
        b = a.copy()
        b[:, 1] = np.tile(np.linspace(-160, 160, base.n_rays), per) * 1.02
        b[:, 2] = -8.0
        am, bm = to_m(a), to_m(b)
        res = pb.rayTestBatch(am, bm, numThreads=1, physicsClientId=world.client)
        n = len(res)

        def listcomp():  # what World.ray_test does now
            return ([r[0] for r in res], [r[1] for r in res], [r[2] for r in res],
                    np.array([r[3] for r in res]), np.array([r[4] for r in res]))

        def fromiter():  # the candidate replacement
            body, link, frac, pos, nrm = zip(*res, strict=True)
            chain = itertools.chain.from_iterable
            return (np.fromiter(body, np.int64, n), np.fromiter(link, np.int64, n),
                    np.fromiter(frac, float, n), np.fromiter(chain(pos), float, 3 * n),
                    np.fromiter(chain(nrm), float, 3 * n))

        reps = 10
        call = _best(lambda: pb.rayTestBatch(am, bm, numThreads=1, physicsClientId=world.client),
                     reps)[0]
        total = _best(lambda: world.ray_test(a, b, threads=1), reps)[0]
        conv_l = _best(listcomp, reps)[0]
        conv_f = _best(fromiter, reps)[0]
    print(f"PyBullet, {n} rays (one scan chunk), 1 thread, best of {reps}: rayTestBatch "
          f"{call * 1e3:.1f} ms; World.ray_test {total * 1e3:.1f} ms; its conversion "
          f"{conv_l * 1e3:.1f} ms = {conv_l / total:.0%} of it; zip + fromiter conversion "
          f"{conv_f * 1e3:.1f} ms ({conv_f / conv_l:.2f}x the current)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
