"""``solecell paper``: regenerate the paper's simulation results (Tables 1-3, Fig. 6-14)."""

from __future__ import annotations

from ._common import positive_int

HELP = "regenerate the paper's simulation results into a folder"
"""The line ``solecell --help`` shows for ``paper``."""


def add_parser(sub) -> None:
    p = sub.add_parser("paper", help=HELP,
                       description="Plan the paper's Table 1 tasks for beta = 0, 0.5, 1, compare with "
                                   "the cubic spline, time both (Table 2), run Table 3's limit "
                                   "cases at beta = 0 and 1 with a verdict per statement of the "
                                   "paper, and Eq. 10 as printed against the corrected form; write "
                                   "CSVs, figures and summary.md into OUT.")
    p.add_argument("-o", "--out", default="runs/paper", help="output folder (default runs/paper)")
    p.add_argument("--repeats", type=positive_int, default=20, help="runs per timing (default 20)")
    p.add_argument("--force", action="store_true", help="replace an existing folder")
    p.set_defaults(func=run)


def run(args) -> int:
    from ..studies import paper_simulation

    res = paper_simulation(args.out, repeats=args.repeats, force=args.force)
    print(f"wrote {res.out_dir}/summary.md")
    for task, d in res.timing_ms.items():
        dev = res.chord_deviation_mm[task]
        print(f"  {task}: planning {d['catmull_rom'][0]:.3f} ms (Catmull-Rom) vs "
              f"{d['cubic'][0]:.3f} ms (cubic); chord deviation 3-4: "
              f"{dev['catmull_rom'][2]:.2f} mm vs {dev['cubic'][2]:.2f} mm")
    for r in res.table3:
        print(f"  Table 3 beta {r.beta:g} case {r.case}: max speed {r.max_speed:.1f} mm/s, max "
              f"acceleration {r.max_acceleration:.1f} mm/s^2, time {r.motion_time:.4f} s "
              f"({r.binding} bound)")
    for b in sorted({r.beta for r in res.table3}):
        held = sum(v.holds[b] for v in res.verdicts)
        print(f"  the paper's Table 3 statements at beta {b:g}: {held} of {len(res.verdicts)} hold")
    return 0
