"""The paper's §4.2 / Fig. 20 on a scanned sole: paths planned through 169, 85 and 43 knots.

A generated sole is scanned with the default scanner, its rim found, and the planner run through
169, 85 and 43 knots of it (beta = 1, the paper's rest-to-rest loop and the periodic C1 loop).
Writes into one folder: ``knot_counts.csv`` (per count and loop mode: the largest and mean
distance to the 169-knot path, the largest to the rim, knot spacing CV), ``knot_counts.md`` and
``knot_counts.png`` (the three paths, and each path's distance to the 169-knot one along it).
The paper reports about 2 mm (43 vs 169) and under 1 mm (85 vs 169).

Usage: python pipelines/study_knot_counts.py [-o runs/knot_counts] [--size 42] [--side right]
       [--yaw 0] [--seed 0] [--force]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from cell.conveyor import SolePose
from cell.io import atomic_path, check_writable
from cell.knots import compare_knot_counts
from cell.plots import figure, save_figure
from cell.rim import distance_to_loop, extract_rim
from cell.scanner import scan
from cell.sole import SoleSpec, make_sole


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("-o", "--out", type=Path, default=Path("runs/knot_counts"))
    p.add_argument("--size", type=float, default=42.0, help="EU size of the generated sole")
    p.add_argument("--side", choices=("left", "right"), default="right")
    p.add_argument("--yaw", type=float, default=0.0, help="sole yaw on the belt, deg")
    p.add_argument("--seed", type=int, default=0, help="scanner noise seed")
    p.add_argument("--force", action="store_true", help="overwrite existing files")
    args = p.parse_args(argv)
    out = {k: args.out / f"knot_counts.{k}" for k in ("csv", "md", "png")}
    for path in out.values():
        check_writable(path, args.force)

    sole = make_sole(SoleSpec(size_eu=args.size, side=args.side))
    cloud = scan(sole, pose=SolePose(0.0, 0.0, args.yaw),
                 rng=np.random.default_rng(args.seed)).points_sole
    rim = extract_rim(cloud)
    studies = {c: compare_knot_counts(rim, closed=c) for c in ("paper", "periodic")}
    rows = [r for s in studies.values() for r in s.rows()]

    cols = list(rows[0])
    with atomic_path(out["csv"], args.force) as tmp:
        tmp.write_text("\n".join([",".join(cols)] + [",".join(
            f"{r[c]:.6g}" if isinstance(r[c], float) else str(r[c]) for c in cols)
            for r in rows]) + "\n")
    paper = studies["paper"]
    lines = ["# Paths through 169, 85 and 43 knots (paper §4.2, Fig. 20)", "",
             f"EU {args.size:g} {args.side} sole, yaw {args.yaw:g} deg, scanner seed {args.seed}: "
             f"{len(cloud)} points, rim {rim.length_mm:.1f} mm. Planner: beta = 1.", "",
             "| knots | loop | max distance to 169-knot path, mm | mean, mm | max to rim, mm |",
             "| --- | --- | --- | --- | --- |"]
    lines += [f"| {r['n_knots']} | {r['closed']} | {r['max_distance_mm']:.3f} | "
              f"{r['mean_distance_mm']:.3f} | {r['rim_max_mm']:.3f} |" for r in rows]
    lines += ["", "The paper: about 2 mm for 43 vs 169 knots, under 1 mm for 85 vs 169.", "",
              "![paths](knot_counts.png)", ""]
    with atomic_path(out["md"], args.force) as tmp:
        tmp.write_text("\n".join(lines))

    fig, (ax, ax2) = figure(2, 1, figsize=(10, 8), gridspec_kw={"height_ratios": [3, 2]})
    ref = paper.paths[169]
    for n, style in zip(paper.counts, ("k-", "b--", "r:"), strict=True):
        path = paper.paths[n]
        ax.plot(path[:, 0], path[:, 1], style, lw=1, label=f"{n} knots")
        k = paper.knots[n].positions
        if n != 169:
            ax.plot(k[:, 0], k[:, 1], style[0] + "o", ms=2.5)
            s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1))]
            ax2.plot(s, distance_to_loop(path, ref), style, lw=1,
                     label=f"{n} knots: max {paper.max_distance_mm[n]:.2f} mm")
    ax.set_aspect("equal")
    ax.set(xlabel="x [mm]", ylabel="y [mm]", title="planned paths (the paper's loop, beta = 1)")
    ax.legend(fontsize=8)
    ax2.set(xlabel="arc length from the heel [mm]", ylabel="distance to 169-knot path [mm]")
    ax2.legend(fontsize=8)
    save_figure(fig, out["png"], force=args.force)
    for r in rows:
        print(f"{r['n_knots']:4d} knots ({r['closed']:8}): max {r['max_distance_mm']:.3f} mm, "
              f"mean {r['mean_distance_mm']:.3f} mm from the 169-knot path")
    print(f"-> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
