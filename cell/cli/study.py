"""``solecell study points|beta|limits``: the paper's experiments on the simulated cell."""

from __future__ import annotations

from ._common import knot_count, nonnegative_int, unit_float

HELP = "the paper's experiments: knot counts, beta, limit cases"
"""The line ``solecell --help`` shows for ``study``."""


def add_parser(sub) -> None:
    from ..dispenser import GLUE_PRESETS
    from ..knots import KNOT_SPACINGS
    from ..studies import DEFAULT_SEEDS, DEFAULT_SIZES, STUDY_METHODS

    p = sub.add_parser("study", help=HELP,
                       description="Run full cell cycles over several sole sizes and seeds, with "
                                   "the paper's method, this project's, or both side by side, and "
                                   "write a CSV + markdown table and figures into one new folder: "
                                   "'points' (169 / 85 / 43 knots, §4.2, Fig. 20), 'beta' (beta "
                                   "per knot spacing and dispenser physics, §4.3, Fig. 23), "
                                   "'limits' (Table 3's cases on the sole rim).")
    p.add_argument("name", choices=["points", "beta", "limits"])
    p.add_argument("-o", "--out", metavar="DIR", help="output folder (default runs/study-NAME)")
    p.add_argument("--method", choices=STUDY_METHODS, default="both",
                   help="paper (uniform-scale timing, first knot repeated with rest at the seam, "
                        "constant flow, every k-th scanned rim point), solecell (this project's "
                        "defaults) or both side by side (default both)")
    sizes = " ".join(f"{s:g}" for s in DEFAULT_SIZES)
    p.add_argument("--sizes", type=float, nargs="+", default=list(DEFAULT_SIZES), metavar="EU",
                   help=f"sole sizes (default {sizes}; EU 42 is the paper's 290 mm sole)")
    p.add_argument("--seeds", type=nonnegative_int, nargs="+", default=list(DEFAULT_SEEDS),
                   help=f"seeds (default {' '.join(map(str, DEFAULT_SEEDS))})")
    p.add_argument("--knots", type=knot_count, default=None,
                   help="knots for the beta study (default 43, as the paper)")
    p.add_argument("--betas", type=unit_float, nargs="+", default=None,
                   help="knot-time exponents (beta: 0 0.5 1; limits: 0 1)")
    p.add_argument("--spacings", choices=KNOT_SPACINGS, nargs="+", default=None,
                   help="knot spacings of the beta study (default all)")
    p.add_argument("--dispenser", choices=list(GLUE_PRESETS), nargs="+", default=None,
                   help="dispenser physics presets of the beta study (default ideal realistic)")
    p.add_argument("--quick", action="store_true",
                   help="a coarse scan (0.5 mm spacing, 250 Hz) for a fast look")
    p.add_argument("--run-figures", action="store_true", help="write each cycle's PNG figures too")
    p.add_argument("--force", action="store_true", help="replace an existing folder")
    p.set_defaults(func=run)


def run(args) -> int:
    from pathlib import Path

    from .. import studies
    from ..cellrun import RunSettings
    from ..errors import InputError
    from ..scanner import ScannerConfig

    base = RunSettings(scanner=ScannerConfig(spacing_mm=0.5, rate_hz=250.0)) if args.quick else None
    out = Path(args.out or f"runs/study-{args.name}")
    kw = dict(sizes=tuple(args.sizes), seeds=tuple(args.seeds), base=base, force=args.force,
              method=args.method, run_figures=args.run_figures)
    given = {"--knots": args.knots, "--spacings": args.spacings, "--dispenser": args.dispenser}
    if args.name != "beta":
        wrong = [flag for flag, v in given.items() if v is not None]
        if wrong:
            raise InputError(f"{', '.join(wrong)}: only for the beta study")
    else:
        kw.update({k: v for k, v in (("n_knots", args.knots), ("spacings", args.spacings),
                                     ("glues", args.dispenser)) if v is not None})
    if args.betas is not None:
        if args.name == "points":
            raise InputError("--betas: for the beta and limits studies (points plans at beta 1)")
        kw["betas"] = tuple(args.betas)
    res = getattr(studies, f"study_{args.name}")(out, **kw)
    print((res.out_dir / "summary.md").read_text())
    return 0
