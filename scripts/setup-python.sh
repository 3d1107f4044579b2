#!/usr/bin/env bash
# Creates .venv with the Python checkers the tests use (an independent CDR implementation, later the rerun
# CLI and pyarrow). Idempotent: reinstalls only when requirements-test.txt changed.
set -euo pipefail
source "$(dirname "$0")/env.sh"
cd "$REPO_ROOT"
req=scripts/requirements-test.txt
stamp=.venv/.requirements-installed
if [ ! -x .venv/bin/python ]; then
  python3 -m venv .venv
fi
if ! cmp -s "$req" "$stamp" 2>/dev/null; then
  .venv/bin/python -m pip install --quiet --disable-pip-version-check -r "$req"
  cp "$req" "$stamp"
fi
