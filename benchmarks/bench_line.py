"""Benchmark of the line: parts per hour in both modes, the tracking target, the pipelining gain.

1. ``solecell line`` with its defaults (5 random soles, belt 100 mm/s, gap 600 mm, 2 worker
   processes) in stop-and-go and in tracking mode: one row each of the table (mode, belt speed,
   parts per hour, robot utilisation, belt stops, worst coverage, mean |offset|, width std,
   wall time), and tracking's parts per hour as a ratio of stop-and-go's.
2. The tracking target on the default cycle: the same plan glued stop-and-go (the baseline) and
   tracked at 100 mm/s with 10 ms encoder latency: coverage, mean |offset|, width std as a ratio
   of the baseline's (issue 15: coverage >= 0.95, |offset| <= 0.3 mm, width std within 20 %).
3. The pipelining gain: the tracking line again with ``--workers 1`` (every part prepared and
   then glued in turn) against its run with 2 (part k+1 prepared in a second process while part
   k is glued), wall time against wall time. Each line is a fresh ``solecell line`` process, as
   a user runs it (start-up included); its CPU time (its worker processes' included) says how
   much of the machine it got.

Run: ``.venv/bin/python benchmarks/bench_line.py [--parts 5]`` (about 5 minutes on 2 cores).
The machine is shared: read the ratios, measured in the same run. On a machine whose cores are
busy with other sessions, Linux's autogroup scheduler gives one session one share of the CPU
however many processes it runs, so there the second process cannot pay; the overlap of the
parts' tasks (their wall time / the line's) is what it gains on free cores.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from cell.cellrun import RunSettings, simulate
from cell.line import LineSettings
from cell.world import World

HEAD = ("mode", "belt mm/s", "parts/h", "robot busy", "stops", "coverage", "|offset| mm",
        "width std mm", "wall s")


def row(s: dict) -> tuple[str, ...]:
    return (s["mode"], f"{s['belt_speed_mm_s']:g}", f"{s['parts_per_hour']:.0f}",
            f"{100 * s['robot_utilisation']:.0f} %", str(s["belt_stops"]),
            f"{s['coverage_min']:.3f}", f"{s['offset_abs_mean_mm']:.3f}",
            f"{s['width_std_mm']:.3f}", f"{s['wall_s']:.0f}")


def table(rows: list[tuple[str, ...]]) -> str:
    return "\n".join("  ".join(f"{v:>12}" for v in r) for r in [HEAD, *rows])


def tracking_target() -> tuple[dict, dict]:
    """The default cycle's headline and tracking figures, stop-and-go and tracked."""
    out = []
    for mode in ("stop-and-go", "tracking"):
        with World() as w:
            res = simulate(dataclasses.replace(RunSettings(), mode=mode), w)
        out.append({**res.summary, **res.stages.get("tracking", {})})
    return out[0], out[1]


def solecell_line(out: Path, *args: str) -> tuple[dict, float, float]:
    """One ``solecell line`` in a fresh process: (its line.json summary, wall s, CPU s)."""
    cpu0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "cell.cli", "line", "--out", str(out), "--no-progress",
                    *args], check=True, stdout=subprocess.DEVNULL, env=dict(os.environ))
    wall = time.perf_counter() - t0
    cpu1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = cpu1.ru_utime - cpu0.ru_utime + cpu1.ru_stime - cpu0.ru_stime
    return json.loads((out / "line.json").read_text())["summary"], wall, cpu


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--parts", type=int, default=LineSettings().parts, help="soles per line")
    args = parser.parse_args(argv)
    base = LineSettings(parts=args.parts)
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, extra in (("stop-and-go", ()), ("tracking", ()),
                            ("serial", ("--workers", "1"))):
            mode = "tracking" if name == "serial" else name
            runs[name] = solecell_line(Path(tmp) / name, "--mode", mode, "--parts",
                                       str(args.parts), *extra)
    lines = {m: runs[m][0] for m in ("stop-and-go", "tracking")}
    stop, track = tracking_target()

    print(f"1. the line: {args.parts} parts, defaults (gap {base.gap_mm:g} mm, transit "
          f"{base.transit_s:g} s, seed {base.seed}); coverage is the worst part's, |offset| and "
          "width std the parts' mean")
    print(table([row(lines[m]) for m in ("stop-and-go", "tracking")]))
    pph = {m: lines[m]["parts_per_hour"] for m in lines}
    print(f"tracking / stop-and-go parts per hour: {pph['tracking'] / pph['stop-and-go']:.2f}x")

    print("\n2. tracking target, the default cycle (belt 100 mm/s, encoder latency 10 ms) against "
          "the same plan glued stop-and-go")
    print(f"coverage {track['coverage']:.4f} (stop-and-go {stop['coverage']:.4f}; target >= 0.95)")
    print(f"mean |offset| {track['offset_abs_mean_mm']:.4f} mm, signed "
          f"{track['offset_mean_mm']:+.4f} mm (stop-and-go {stop['offset_mean_mm']:+.4f} mm; "
          "target <= 0.3 mm)")
    print(f"width std {track['width_std_mm']:.4f} mm vs {stop['width_std_mm']:.4f} mm = "
          f"{track['width_std_mm'] / stop['width_std_mm']:.3f}x (target within 1 +- 0.2)")
    print(f"encoder estimate error mean {track['encoder_error_mean_mm']:.4f} mm; belt travel "
          f"{track['belt_travel_mm']:.0f} mm during the cycle; largest feasible belt speed "
          f"{track['max_belt_speed_mm_s']:.1f} mm/s")

    (two, wall2, cpu2), (one, wall1, cpu1) = runs["tracking"], runs["serial"]
    print(f"\n3. pipelining, the tracking line in a fresh process: 1 worker {wall1:.1f} s wall "
          f"({cpu1:.1f} s CPU), 2 worker processes {wall2:.1f} s wall ({cpu2:.1f} s CPU): "
          f"{wall1 / wall2:.2f}x faster; share of the machine it got: {cpu1 / wall1:.2f} vs "
          f"{cpu2 / wall2:.2f} cores; overlap of the parts' tasks with 2 workers (their wall time "
          f"/ the line's): {two['pipelining_speedup']:.2f}x; same parts per hour: "
          f"{one['parts_per_hour']:.0f} vs {two['parts_per_hour']:.0f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
