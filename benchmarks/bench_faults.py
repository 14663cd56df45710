"""Benchmark: what the guarantees of issue 12 cost, each against its baseline in the same run.

1. Reading a user mesh: :func:`cell.sole.load_sole` (read, watertight, upright and one-top-rim
   checks, the top rim from the faces, the glue path 3 mm inward on the mesh) against the part
   of it the old reader did (trimesh read + watertight check), on the default sole's STL.
2. Keeping PyBullet's output off the terminal: :meth:`cell.world.World.load_urdf` (its call in
   :func:`cell.quiet.to_log`) against a bare ``pybullet.loadURDF`` of the project's arm.
3. Checking a run before its first stage: settings + :func:`cell.limits.check_run` against the
   settings alone (parametric sole), and for a user mesh.

Times are the best of --repeat; the machine is shared, so ratios say more than absolute times.

Run:  .venv/bin/python benchmarks/bench_faults.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import tempfile
import time


def _best(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--repeat", type=int, default=5)
    args = p.parse_args(argv)

    import trimesh

    from cell.arm import DEFAULT_URDF
    from cell.cellrun import RunSettings
    from cell.limits import check_run
    from cell.sole import load_sole, make_sole
    from cell.world import World, pb

    with tempfile.TemporaryDirectory() as tmp:
        stl = make_sole().save(tmp)["mesh"]

        def old_read():
            mesh = trimesh.load(stl, force="mesh")
            assert trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).is_watertight

        base = _best(old_read, args.repeat)
        ours = _best(lambda: load_sole(stl, margin_mm=3.0), args.repeat)
        print(f"1. read a user mesh: {1e3 * ours:.0f} ms with its rim, glue path and checks, "
              f"{1e3 * base:.0f} ms read + watertight only: {ours / base:.2f}x")

        with World() as world:
            bare = _best(lambda: pb.loadURDF(str(DEFAULT_URDF), useFixedBase=True,
                                             physicsClientId=world.client), args.repeat)
            quiet = _best(lambda: world.load_urdf(DEFAULT_URDF), args.repeat)
        print(f"2. load the arm's URDF: {1e3 * quiet:.2f} ms with its output to the log, "
              f"{1e3 * bare:.2f} ms bare: {quiet / bare:.2f}x")

        plain = _best(lambda: RunSettings(), args.repeat)
        checked = _best(lambda: check_run(RunSettings()), args.repeat)
        mesh = _best(lambda: check_run(RunSettings(mesh=str(stl))), args.repeat)
        print(f"3. check a run before its first stage: {1e3 * checked:.2f} ms (parametric), "
              f"{1e3 * mesh:.2f} ms (user mesh), settings alone {1e3 * plain:.2f} ms: "
              f"{checked / plain:.2f}x, {mesh / plain:.2f}x")


if __name__ == "__main__":
    main()
