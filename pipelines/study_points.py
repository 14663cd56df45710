"""Study 'points' of the paper's experiments on the simulated cell (see `solecell study --help`).

Usage: python pipelines/study_points.py [-o DIR] [--method paper|solecell|both] [--sizes 38 42 46]
       [--seeds 0 1 2] [--quick] [--force]
"""

from __future__ import annotations

import sys

from cell.cli import main as cli


def main(argv: list[str] | None = None) -> int:
    return cli(["study", "points", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
