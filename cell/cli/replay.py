"""``solecell replay``: a 3-D replay of a finished run folder, as one HTML file that works offline.

The page shows the belt, the sole, the scan cloud, the knots, the planned path coloured by speed,
the arm moving along its joint trajectory and the glue landing (when the folder has
``droplets.csv``), with play/pause and a time slider. ``replay.html#t=end`` opens at the end,
``#view=top`` looks straight down on the sole.
"""

from __future__ import annotations

HELP = "a 3-D replay (one offline HTML file) of a run folder"
"""The line ``solecell --help`` shows for ``replay``."""


def add_parser(subparsers) -> None:
    p = subparsers.add_parser(
        "replay", help=HELP,
        description=__doc__.split("\n\n", 1)[1] if __doc__ else None)
    p.add_argument("run_dir", metavar="RUN_DIR", help="a finished run folder (solecell run)")
    p.add_argument("-o", "--out", metavar="replay.html", help="the page to write "
                                                              "(default RUN_DIR/replay.html)")
    p.add_argument("--force", action="store_true", help="overwrite the page")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from ..io import check_writable
    from ..replay import scene_from_run, write_replay

    out = check_writable(Path(args.out) if args.out else Path(args.run_dir) / "replay.html", args.force)
    path = write_replay(out, scene_from_run(args.run_dir), force=args.force)
    print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB); open it in a browser "
          f"(#t=end: the end of the cycle)")
    return 0
