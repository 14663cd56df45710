"""``solecell study points|beta|limits``: the paper's experiments on the simulated cell."""

from __future__ import annotations

from ._common import positive_int


def add_parser(sub) -> None:
    p = sub.add_parser("study", help="the paper's experiments: knot counts, beta, limit cases",
                       description="Run full cell cycles over several sole sizes and seeds and "
                                   "write a CSV + markdown table and figures into one folder: "
                                   "'points' (169 / 85 / 43 knots, §4.2), 'beta' (beta with the "
                                   "paper's and this project's timing laws and flow modes, §4.3), "
                                   "'limits' (Table 3's cases on the sole rim).")
    p.add_argument("name", choices=["points", "beta", "limits"])
    p.add_argument("-o", "--out", metavar="DIR", help="output folder (default runs/study-NAME)")
    p.add_argument("--sizes", type=float, nargs="+", default=[38.0, 44.0], metavar="EU",
                   help="sole sizes (default 38 44)")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="seeds (default 0 1)")
    p.add_argument("--knots", type=positive_int, default=None,
                   help="knots for the beta study (default 43, as the paper)")
    p.add_argument("--quick", action="store_true",
                   help="a coarse scan (0.5 mm spacing, 250 Hz) for a fast look")
    p.add_argument("--force", action="store_true", help="write into an existing folder")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from .. import studies
    from ..cellrun import RunSettings
    from ..scanner import ScannerConfig

    base = RunSettings(scanner=ScannerConfig(spacing_mm=0.5, rate_hz=250.0)) if args.quick else None
    out = Path(args.out or f"runs/study-{args.name}")
    kw = dict(sizes=tuple(args.sizes), seeds=tuple(args.seeds), base=base, force=args.force)
    if args.name == "beta" and args.knots:
        kw["n_knots"] = args.knots
    res = getattr(studies, f"study_{args.name}")(out, **kw)
    print((res.out_dir / "summary.md").read_text())
    return 0
