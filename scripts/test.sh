#!/usr/bin/env bash
# The whole test suite: formatting, lints, every crate's tests and the cross-process tests.
set -euo pipefail
source "$(dirname "$0")/env.sh"
cd "$REPO_ROOT"
scripts/setup-system.sh
scripts/setup-python.sh
cargo fmt --all --check
cargo clippy --workspace --all-targets --locked -- -D warnings
cargo test --workspace --locked
