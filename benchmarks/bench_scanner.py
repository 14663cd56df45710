"""Benchmark: a full default scan of the default sole, both ray casters side by side.

For each caster (open3d RaycastingScene, PyBullet rayTestBatch) and 1 and 2 threads: wall and CPU
time of one full default scan (~1300 rays x ~1500 profiles, plus the camera rays), the time
spent placing the sole's PyBullet body and inside the caster, and rays per second, each also as
a ratio to the open3d one-thread run measured in the same process. The machine is shared: the
runs of the four cases are interleaved, repeated, and their medians printed (with the best wall
time, the load average before and after, and "others": how many cores other processes kept
busy during the runs, from /proc/stat; on 2 cores, 2-thread figures mean little when it is ~1).
Then whether open3d's calls release the GIL (they do not: a worker thread casting the next chunk
could not overlap the Python between calls), and where PyBullet's time goes: ``rayTestBatch``
itself against ``World.ray_test``'s conversion of its result tuples into arrays, on one chunk.

Issue target: a full default scan in <= 1 s on one core, <= 0.6 s on two.

Run:  .venv/bin/python benchmarks/bench_scanner.py [--repeat 5] [--pybullet-repeat 1] [--quick]
"""

from __future__ import annotations

import argparse
import gc
import itertools
import os
import statistics
import sys
import threading
import time
from dataclasses import replace

import numpy as np

import cell  # noqa: F401  (first: cell.world imports pybullet without its build-time banner)


def _instrument(cls, names, acc):
    """Wrap methods of ``cls`` to add up their time (and their first argument's length)."""
    for name in names:
        original = getattr(cls, name)

        def timed(self, arg, *a, _f=original, **kw):
            t = time.perf_counter()
            out = _f(self, arg, *a, **kw)
            acc["s"] += time.perf_counter() - t
            acc["n"] += len(arg) if hasattr(arg, "__len__") else 0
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


def _busy_s() -> float:
    """CPU seconds the whole machine has spent busy (Linux /proc/stat; nan elsewhere)."""
    try:
        with open("/proc/stat") as f:
            ticks = [int(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return float("nan")
    return (sum(ticks) - ticks[3] - ticks[4]) / os.sysconf("SC_CLK_TCK")  # all but idle, iowait


def _releases_gil(call) -> tuple[bool, float]:
    """(whether ``call()`` releases the GIL, its wall time with a spinning Python thread).

    With a 0.2 s switch interval, a call that releases the GIL lets the spinner take it and then
    waits up to 0.2 s to get it back; a call that keeps it returns in its own time.
    """
    old, stop = sys.getswitchinterval(), threading.Event()

    def spin():
        while not stop.is_set():
            pass

    sys.setswitchinterval(0.2)
    spinner = threading.Thread(target=spin)
    try:
        spinner.start()
        t = time.perf_counter()
        call()
        dt = time.perf_counter() - t
    finally:
        stop.set()
        spinner.join()
        sys.setswitchinterval(old)
    return dt > 0.1, dt


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5, help="runs per open3d case (median)")
    parser.add_argument("--pybullet-repeat", type=int, default=1, help="runs per PyBullet case")
    parser.add_argument("--quick", action="store_true", help="coarse scans (a smoke run)")
    args = parser.parse_args(argv)

    import open3d as o3d
    import pybullet as pb

    import cell.scanner as scanner
    from cell.conveyor import Conveyor
    from cell.sole import make_sole
    from cell.world import World, to_m

    sole = make_sole()
    base = scanner.ScannerConfig()
    if args.quick:
        base = replace(base, spacing_mm=1.0, rate_hz=100.0)
    cast, place = {"s": 0.0, "n": 0}, {"s": 0.0, "n": 0}
    _instrument(scanner._Open3dCaster, ("first_hits", "occluded"), cast)
    _instrument(scanner._PybulletCaster, ("first_hits", "occluded"), cast)
    _instrument(Conveyor, ("place",), place)
    for caster, threads in itertools.product(scanner._CASTERS, (1, 2)):  # compile, warm up
        scanner.scan(sole, scanner=replace(base, spacing_mm=4.0, rate_hz=20.0, caster=caster,
                                           threads=threads), rng=np.random.default_rng(0))

    print(f"default sole: {len(sole.faces)} triangles; scanner: {base.n_rays} rays/profile, "
          f"line spacing {100.0 / base.rate_hz:.2f} mm; load average "
          f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores")
    runs = {}

    def run(caster, threads):
        cfg = replace(base, caster=caster, threads=threads)
        cast.update(s=0.0, n=0)
        place.update(s=0.0, n=0)
        # Every run starts from an empty garbage-collector generation: the sole's PyBullet body
        # (World.add_mesh's tolist()) makes ~60 k lists, and a full collection (~0.1 s) would
        # otherwise land in every other run, i.e. always in the same case of the interleaving.
        gc.collect()
        busy = _busy_s()
        wall, cpu, s = _best(lambda: scanner.scan(sole, scanner=cfg,
                                                  rng=np.random.default_rng(0)), 1)
        others = (_busy_s() - busy - cpu) / wall  # cores busy with other processes meanwhile
        runs.setdefault((caster, threads), []).append(
            (wall, cpu, place["s"], cast["s"], cast["n"], s.rays_cast, max(others, 0.0)))

    for _ in range(max(1, args.repeat)):  # interleaved: load changes hit every case alike
        for threads in (1, 2):
            run("open3d", threads)
    for _ in range(max(1, args.pybullet_repeat)):
        for threads in (1, 2):
            run("pybullet", threads)

    print(f"{'caster':9} {'threads':>7} {'runs':>4} {'wall s':>7} {'best s':>7} {'cpu s':>6} "
          f"{'place s':>7} {'cast s':>6} {'rays':>8} {'Mrays/s scan':>12} {'Mrays/s cast':>12} "
          f"{'wall vs o3d/1':>13} {'others':>6}")
    med = {}
    for (caster, threads), rows in runs.items():
        wall, cpu, plc, cst, n_cast, rays, others = (statistics.median(c)
                                                     for c in zip(*rows, strict=True))
        med[caster, threads] = wall
        print(f"{caster:9} {threads:>7} {len(rows):>4} {wall:7.3f} {min(r[0] for r in rows):7.3f} "
              f"{cpu:6.3f} {plc:7.3f} {cst:6.3f} {int(rays):8d} {rays / wall / 1e6:12.2f} "
              f"{n_cast / cst / 1e6:12.2f} {wall / med['open3d', 1]:13.2f} {others:6.2f}")
    o1, o2 = med["open3d", 1], med["open3d", 2]
    print(f"open3d vs pybullet, whole scan: {med['pybullet', 1] / o1:.1f}x faster on 1 thread, "
          f"{med['pybullet', 2] / o2:.1f}x on 2; open3d 2 threads / 1 thread: {o2 / o1:.2f}; "
          f"load average now {os.getloadavg()[0]:.2f}")
    if not args.quick:
        print(f"target <= 1 s on one core: {'met' if o1 <= 1.0 else 'NOT met'} ({o1:.2f} s); "
              f"<= 0.6 s on two: {'met' if o2 <= 0.6 else 'NOT met'} ({o2:.2f} s) (medians)")

    # open3d and the GIL: a chunk of the scan's laser rays against the sole.
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(sole.vertices.astype(np.float32)),
                        o3d.core.Tensor(sole.faces.astype(np.uint32)))
    per = scanner._CHUNK_RAYS // base.n_rays
    rays = np.zeros((per * base.n_rays, 6), np.float32)
    rays[:, 0] = np.repeat(np.linspace(-100, 100, per), base.n_rays)
    rays[:, 2] = base.stand_off_mm
    rays[:, 4] = np.tile(np.linspace(-160, 160, base.n_rays), per) * 1.02
    rays[:, 5] = -1.02 * base.stand_off_mm
    tensor = o3d.core.Tensor.from_numpy(rays)
    scene.cast_rays(tensor, nthreads=1)
    gil = []
    for name, call in (("cast_rays", lambda: scene.cast_rays(tensor, nthreads=1)),
                       ("test_occlusions", lambda: scene.test_occlusions(
                           tensor, tnear=0.0, tfar=1.0, nthreads=1)),
                       ("time.sleep(5 ms)", lambda: time.sleep(0.005))):
        released, dt = _releases_gil(call)
        gil.append(f"{name} {'releases' if released else 'keeps'} it ({dt * 1e3:.1f} ms)")
    print(f"open3d and the GIL, {len(rays)} rays, with a spinning Python thread and a 200 ms "
          f"switch interval: {'; '.join(gil)}")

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
