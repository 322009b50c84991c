#!/usr/bin/env bash
# mypy cannot follow the install-time mapping of the top-level folders onto
# `lipsynch.*`, so give it the same layout through symlinks in .venv.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$here"
view=".venv/typecheck"
mkdir -p "$view/lipsynch"
for folder in common server client; do
    ln -sfn "$here/$folder" "$view/lipsynch/$folder"
done
MYPYPATH="$view" .venv/bin/mypy --cache-dir .venv/mypy-cache --namespace-packages --explicit-package-bases -p lipsynch.common -p lipsynch.server -p lipsynch.client
