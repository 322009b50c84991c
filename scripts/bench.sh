#!/usr/bin/env bash
# Every benchmark, one table: each performance target, today's figure, pass or short
# (scripts/bench.py; --help explains, --list shows the benchmarks). Installs what is missing
# first, as the test command does. Writes out/bench.json unless --json says otherwise.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
bash scripts/bootstrap.sh
exec .venv/bin/python scripts/bench.py "$@"
