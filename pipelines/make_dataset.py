"""Generate a dataset of random cell cycles (the same as ``solecell dataset``; see its --help).

Usage: python pipelines/make_dataset.py --n 100 --out data/sets/demo [--backend local|ray] [--workers 2]
"""

from __future__ import annotations

import sys

from cell.cli import main as cli


def main(argv: list[str] | None = None) -> int:
    return cli(["dataset", *(sys.argv[1:] if argv is None else argv)])


if __name__ == "__main__":
    sys.exit(main())
