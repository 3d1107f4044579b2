#!/usr/bin/env bash
# The whole test suite: formatting, lints, every crate's tests and the cross-process tests.
set -euo pipefail
source "$(dirname "$0")/env.sh"
cd "$REPO_ROOT"
scripts/setup-system.sh
scripts/setup-python.sh
cargo fmt --all --check
cargo clippy --workspace --all-targets --locked -- -D warnings
scripts/check-laptop-deps.sh
# The test binaries with glibc keeping freed memory, as `policy` and `stack` set it for themselves
# (policy/src/memory.rs): the learning tests train networks, and without it every tensor faults its pages in
# again (policy/tests/learning.rs: 141 s -> 84 s on a busy machine).
MALLOC_MMAP_THRESHOLD_=33554432 MALLOC_TRIM_THRESHOLD_=2147483647 cargo test --workspace --locked
