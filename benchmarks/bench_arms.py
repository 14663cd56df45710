"""The per-arm table: each arm of ``tests/robot_cases.arm_profiles`` runs the default cycle.

For the built-in Indy7 and pybullet_data's KUKA iiwa, xArm6 and Panda (each with the tool link,
TCP offset, base and gains a user would give, as the README shows), one default cycle each
(``solecell run`` settings): coverage, tracking error max, TCP speed off the plan (20 ms means,
as a fraction of the plan's top speed), the cycle time, the clearance found, the start found
(joint-limit margin), the wall time of the IK stage (start search, IK, collision check) against
the built-in arm's in the same run (after a warm-up cycle), and the warnings.

Run: ``.venv/bin/python benchmarks/bench_arms.py [--arms indy7 xarm6]``.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from robot_cases import arm_profiles  # noqa: E402

from cell.cellrun import RunSettings, simulate  # noqa: E402
from cell.errors import CellError  # noqa: E402
from cell.world import World  # noqa: E402


def main(argv=None) -> int:
    profiles = arm_profiles()
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--arms", nargs="+", default=list(profiles), choices=list(profiles))
    args = parser.parse_args(argv)
    print(f"{'arm':10s} {'coverage':>8s} {'track max':>10s} {'speed err':>9s} {'cycle':>7s} "
          f"{'clearance':>9s} {'margin':>6s} {'IK stage':>14s}")
    base = None
    with World() as w:  # warm-up: numba's start-up and the compiled loops' cache loads
        simulate(RunSettings(robot=profiles["indy7"][0], layout=profiles["indy7"][1]), w)
    for name in args.arms:
        profile, layout = profiles[name]
        try:
            with World() as w:
                res = simulate(RunSettings(robot=profile, layout=layout), w)
        except CellError as exc:
            print(f"{name:10s} stops: {exc}")
            continue
        h, ik = res.summary, res.timings_s["ik"]
        base = ik if base is None else base
        clear = h.get("clearance_min_mm")
        print(f"{name:10s} {h['coverage']:8.3f} {h['tracking_error_max_mm']:8.3f} mm "
              f"{100 * h['tcp_speed_error_max']:7.2f} % {h['cycle_time_s']:5.2f} s "
              f"{'> 5 mm' if clear is None else f'{clear:.1f} mm':>9s} "
              f"{res.stages['ik']['start']['margin']:6.2f} {ik:6.2f} s {ik / base:4.2f}x")
        for line in res.warnings:
            print(f"{'':10s} warning: {line}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
