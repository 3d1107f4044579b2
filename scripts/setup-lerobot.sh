#!/usr/bin/env bash
# The venv with the real `lerobot` package (torch included, a few GB) that tests/lerobot.rs reads and writes
# datasets with (scripts/setup-venv.sh; the first install downloads from PyPI, about 10 min here).
# Prints the venv's python on its last line.
exec "$(dirname "$0")/setup-venv.sh" lerobot
