#!/usr/bin/env bash
# The venv with the real `lerobot` package (torch included, a few GB) that tests/lerobot.rs reads and writes
# datasets with. It lives outside the clone, in TIDYBOT_VENVS (default /var/tmp/tidybot-venvs), one per
# version of scripts/requirements-lerobot.txt (its hash names the directory), so clones and CI runs share it
# and nothing is reinstalled until the pins change. The first install downloads from PyPI (about 10 min here).
# Prints the venv's python on its last line.
set -euo pipefail
cd "$(dirname "$0")/.."
req=scripts/requirements-lerobot.txt
key="$(sha256sum "$req" | cut -c1-12)"
venv="${TIDYBOT_VENVS:-/var/tmp/tidybot-venvs}/lerobot-$key"
# `.installed` is written last: a venv without it was cut off mid-install and is made again.
if [ ! -f "$venv/.installed" ]; then
  mkdir -p "$(dirname "$venv")"
  rm -rf "$venv"
  python3 -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req" >&2
  touch "$venv/.installed"
fi
echo "$venv/bin/python"
