#!/usr/bin/env bash
# Set up, then run the whole test suite, slow end-to-end tests included, on all cores.
set -euo pipefail
cd "$(dirname "$0")"
./setup.sh dev,ray
exec .venv/bin/python -m pytest -m "" -n auto -q "$@"
