#!/usr/bin/env bash
# The main job, end to end, on what exists so far: build the stack in release mode, print the arm's FK at its
# home posture from our URDF, and measure bus round trips between two processes over Zenoh on loopback.
set -euo pipefail
source "$(dirname "$0")/env.sh"
cd "$REPO_ROOT"
cargo build --release --locked --workspace --bins
bin="$CARGO_TARGET_DIR/release"
echo "2F-85 tool frame at the Gen3 home posture (base_link):"
"$bin/arm" fk 0 0.26179939 3.14159265 -2.26892803 0 0.95993109 1.57079633
echo
"$bin/stack" bench bus "$@"
