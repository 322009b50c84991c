#!/usr/bin/env bash
# The test command: installs what is missing, then lints, checks formatting,
# type-checks strictly and runs the whole test suite. Extra arguments go to pytest.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
bash scripts/bootstrap.sh

echo "== ruff"
.venv/bin/ruff check common server client tests scripts
.venv/bin/ruff format --check common server client tests scripts
echo "== mypy --strict (common/, server/, client/)"
bash scripts/typecheck.sh
echo "== pytest"
# The suite starts a few hundred Python processes (calls, render, analysis and camera processes),
# each importing the project: with its bytecode written once, each starts about 0.2 s sooner.
unset PYTHONDONTWRITEBYTECODE
# Two workers, each taking whole test files (so a module's call fixture runs once): the suite's calls
# and browsers mostly wait on real clocks, and with one worker about one of the two cores stood idle.
# `-n 0` among the arguments runs it in one process.
status=0
.venv/bin/python -m pytest -q -n 2 --dist loadfile "$@" || status=$?
# pytest's 5 means no test ran at all: that is a failure here, not a pass.
if [[ $status == 5 ]]; then echo "no tests ran"; exit 1; fi
exit $status
