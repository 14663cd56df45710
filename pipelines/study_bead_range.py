"""The paper's "maximum 4 mm deviation in width" at beta = 0 (§4.3), against the glue flow.

Full cycles with the paper's method (uniform-scale timing, the first knot repeated, constant flow,
43 knots every k-th scanned rim point) on the EU 42 sole, at beta = 0 and 1, for several flows,
with the chosen dispenser preset: the width's range away from the seam (``width_range_mm``, what
the 4 mm compares with), its largest deviation from the mean and the mean width, mean ± std over
the seeds. Runs are made in a temporary folder; nothing is kept.

Usage: python pipelines/study_bead_range.py [--flows 150 225 300 400] [--seeds 0 1 2]
       [--dispenser realistic] [--quick]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from cell.cellrun import RunSettings, run_cell
from cell.dispenser import GLUE_PRESETS
from cell.errors import CellError
from cell.scanner import ScannerConfig


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--flows", type=float, nargs="+", default=[150.0, 225.0, 300.0, 400.0],
                   help="glue flows [mm^3/s]")
    p.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    p.add_argument("--dispenser", choices=list(GLUE_PRESETS), default="realistic")
    p.add_argument("--quick", action="store_true", help="a coarse scan (0.5 mm, 250 Hz)")
    args = p.parse_args(argv)
    base = RunSettings(scanner=ScannerConfig(spacing_mm=0.5, rate_hz=250.0)) if args.quick \
        else RunSettings()
    print("beta  flow mm3/s  width mean mm   range away mm   max dev away mm")
    try:
        for beta in (0.0, 1.0):
            for flow in args.flows:
                rows = []
                for seed in args.seeds:
                    d = base.to_dict()
                    d.update(seed=seed, beta=beta, n_knots=43, timing="uniform-scale",
                             closed="paper", knot_spacing="subsample")
                    d["sole"]["size_eu"] = 42.0
                    d["glue"].update(flow_mode="constant", flow_mm3_s=flow,
                                     **GLUE_PRESETS[args.dispenser])
                    with tempfile.TemporaryDirectory() as tmp:
                        h = run_cell(RunSettings.from_dict(d), Path(tmp) / "run", figures=False,
                                     replay=False).summary
                    rows.append([h["width_mean_mm"], h["width_range_mm"], h["width_max_deviation_mm"]])
                m, s = np.mean(rows, axis=0), np.std(rows, axis=0)
                print(f"{beta:4g}  {flow:10g}  " + "  ".join(f"{a:6.2f} ± {b:4.2f}"
                                                            for a, b in zip(m, s, strict=True)))
    except CellError as exc:  # bad input: one line, status 2 (as the CLI)
        print(f"study_bead_range: error: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
