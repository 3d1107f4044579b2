#!/usr/bin/env bash
# The whole test suite: formatting, lints, every crate's tests and the cross-process tests.
set -euo pipefail
source "$(dirname "$0")/env.sh"
cd "$REPO_ROOT"
scripts/setup-system.sh
scripts/setup-python.sh
scripts/setup-lerobot.sh >/dev/null   # the real lerobot package, in a venv outside the clone (tests/lerobot.rs)
scripts/setup-venv.sh rerun-newest >/dev/null   # the newest rerun CLI, beside the pinned one (tests/rrd_robot.rs)
cargo fmt --all --check
cargo fmt --manifest-path fuzz/Cargo.toml --check   # the fuzz targets: their own workspace (fuzz/README.md)
cargo clippy --workspace --all-targets --locked -- -D warnings
scripts/check-laptop-deps.sh
# No file-level import cycle in any crate (the checker first checks itself).
python3 scripts/check-import-cycles.py --self-test
python3 scripts/check-import-cycles.py
# No source file over 500 lines (vendored upstream code aside: see vendor/*/PATCH.md).
long="$(git ls-files '*.rs' | grep -v '^vendor/' | xargs wc -l | awk '$2 != "total" && $1 > 500')"
[ -z "$long" ] || { echo "source files over 500 lines:"; echo "$long"; exit 1; }
# Every document a source file cites is in the repository (the spec's files by their docs/spec/ path).
missing="$({ git grep -ohE 'docs/[A-Za-z0-9_/.-]+\.md' -- '*.rs' || true; } | sort -u | while read -r f; do
  [ -f "$f" ] || echo "$f"; done)"
bare="$({ git grep -nE '\b(stack|policy|robot|dependencies)\.md' -- '*.rs' || true; } | grep -v 'docs/spec/' || true)"
[ -z "$missing$bare" ] || { echo "citations that do not resolve:"; echo "$missing$bare"; exit 1; }
# The test binaries with glibc keeping freed memory, as `policy` and `stack` set it for themselves
# (policy/src/memory.rs): the learning tests train networks, and without it every tensor faults its pages in
# again (policy/tests/learning.rs: 141 s -> 84 s on a busy machine).
MALLOC_MMAP_THRESHOLD_=33554432 MALLOC_TRIM_THRESHOLD_=2147483647 cargo test --workspace --locked
# Every fuzz target from its committed seed corpus, briefly (a smoke: it builds, and nothing it reaches in that
# time crashes); FUZZ_SECONDS=0 skips it. Longer runs and their figures: fuzz/README.md.
if [ "${FUZZ_SECONDS:-60}" != 0 ]; then
  scripts/fuzz.sh "${FUZZ_SECONDS:-60}"
fi
