#!/usr/bin/env bash
# setup-venv.sh NAME: a venv with scripts/requirements-NAME.txt, for the heavy or extra Python clients the
# tests drive (the real `lerobot` package with torch, a newer rerun CLI). It lives outside the clone, in
# TIDYBOT_VENVS (default /var/tmp/tidybot-venvs), one per version of the pins (their hash names the
# directory), so clones and CI runs share it and nothing is reinstalled until the pins change.
# Prints the venv's python on its last line.
set -euo pipefail
cd "$(dirname "$0")/.."
name="${1:?usage: setup-venv.sh NAME (scripts/requirements-NAME.txt)}"
req="scripts/requirements-$name.txt"
key="$(sha256sum "$req" | cut -c1-12)"
venv="${TIDYBOT_VENVS:-/var/tmp/tidybot-venvs}/$name-$key"
# `.installed` is written last: a venv without it was cut off mid-install and is made again.
if [ ! -f "$venv/.installed" ]; then
  mkdir -p "$(dirname "$venv")"
  rm -rf "$venv"
  python3 -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req" >&2
  touch "$venv/.installed"
fi
echo "$venv/bin/python"
