"""Regenerate the paper's simulation results (§3: Tables 1-3, Fig. 6-14) into one folder.

Usage: python pipelines/paper_simulation.py [-o runs/paper] [--repeats 20] [--force]
(the same as ``solecell paper``).
"""

from __future__ import annotations

import sys

from cell.cli import main as cli


def main(argv: list[str] | None = None) -> int:
    return cli(["paper", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
