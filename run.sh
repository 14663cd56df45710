#!/usr/bin/env bash
# Set up, then run one full SoleCell cycle; extra arguments go to `solecell run`.
set -euo pipefail
cd "$(dirname "$0")"
./setup.sh dev
exec .venv/bin/solecell run "$@"
