#!/usr/bin/env bash
# Set up, lint and type-check, then run the whole test suite, slow end-to-end tests included,
# on all cores.
set -euo pipefail
cd "$(dirname "$0")"
./setup.sh dev,ray,video
.venv/bin/ruff check --quiet .   # lint: one line per finding
.venv/bin/mypy cell              # types of the library (pyproject.toml's [tool.mypy])
exec .venv/bin/python -m pytest -m "" -n auto -q "$@"
