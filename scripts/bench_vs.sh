#!/usr/bin/env bash
# Our networks against PyTorch (CPU) and ONNX Runtime on one CP-1 step of identical weights and inputs, same
# thread count, one table with ratios (scripts/bench_vs.py). Usage: scripts/bench_vs.sh [PRESET] (paper by
# default); RUNS (20) timed runs of each part, THREADS (all cores) for every engine. Run it on a quiet machine.
#
# torch comes from the lerobot venv (scripts/setup-lerobot.sh, a few GB, made once); ONNX Runtime and the
# exporter's packages go in a small venv beside it, keyed by both pin files, that sees the lerobot venv's
# packages through a .pth file.
set -euo pipefail
cd "$(dirname "$0")/.."
source scripts/env.sh
preset="${1:-paper}"
runs="${RUNS:-20}"
threads="${THREADS:-$(nproc)}"

torch_python="$(scripts/setup-lerobot.sh | tail -n 1)"
key="$(cat scripts/requirements-bench.txt scripts/requirements-lerobot.txt | sha256sum | cut -c1-12)"
venv="${TIDYBOT_VENVS:-/var/tmp/tidybot-venvs}/bench-$key"
if [ ! -f "$venv/.installed" ]; then
  rm -rf "$venv"
  python3 -m venv "$venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps -r scripts/requirements-bench.txt >&2
  torch_site="$("$torch_python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
  own_site="$("$venv/bin/python" -c 'import sysconfig; print(sysconfig.get_paths()["purelib"])')"
  echo "$torch_site" >"$own_site/lerobot-venv.pth"
  touch "$venv/.installed"
fi

# The test command's build: the policy crate and its kernels are optimised there (Cargo.toml), as in `policy
# bench` (docs/benchmarks.md).
bin="$(stack_binaries)"
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
RAYON_NUM_THREADS="$threads" "$bin/policy" bench-export --preset "$preset" --out "$out" --runs "$runs"
"$venv/bin/python" scripts/bench_vs.py "$out" --runs "$runs" --threads "$threads" ${BENCH_JSON:+--json "$BENCH_JSON"}
