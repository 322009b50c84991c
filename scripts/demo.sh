#!/usr/bin/env bash
# The main job: installs what is missing, then runs `lipsynch demo`.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
bash scripts/bootstrap.sh
exec .venv/bin/lipsynch demo "$@"
