"""One full cell cycle into a run folder (the same as ``solecell run``; see its --help).

Usage: python pipelines/run_cell.py [--out DIR] [--size 42] [--n 85] [--beta 1] ...
"""

from __future__ import annotations

import sys

from cell.cli import main as cli


def main(argv: list[str] | None = None) -> int:
    return cli(["run", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
