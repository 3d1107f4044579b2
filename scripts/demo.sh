#!/usr/bin/env bash
# The main job, end to end, on what exists so far: build the stack in release mode, print the arm's FK and IK
# from our URDF, score the simulator's scripted expert on both tasks (with both cameras rendered), write a
# contact sheet of an episode, collect three demonstrations into a LeRobot v3 dataset (with rerun recordings)
# and verify it, run the committed consistency policy in closed loop (`stack demo`), and measure bus round trips between two processes over Zenoh on loopback.
set -euo pipefail
source "$(dirname "$0")/env.sh"
"$(dirname "$0")/setup-python.sh"   # pyarrow and the rerun CLI for `replay verify` and the viewer
cd "$REPO_ROOT"
cargo build --release --locked --workspace --bins
bin="$CARGO_TARGET_DIR/release"
echo "2F-85 tool frame at the Gen3 home posture (base_link):"
"$bin/arm" fk 0 0.26179939 3.14159265 -2.26892803 0 0.95993109 1.57079633
echo "IK back to that pose from the retract posture:"
"$bin/arm" ik 0.576665 0.001346 0.433724 0.5 0.5 0.5 0.5 --seed 0 -0.349 3.1416 -2.548 0 -0.873 1.5708
echo
for task in lift_cube cube_to_bin; do
  "$bin/sim" expert --task "$task" --episodes 20 --seed 0 2>/dev/null | tail -1
done
"$bin/sim" sheet --task cube_to_bin --seed 3 --out "$REPO_ROOT/target-demo/sim_sheet.png"
rm -rf "$REPO_ROOT/target-demo/dataset"
"$bin/teleop" collect --expert --episodes 3 --task cube_to_bin --seed 0 --out "$REPO_ROOT/target-demo/dataset"
"$bin/replay" verify "$REPO_ROOT/target-demo/dataset"
# The committed lite consistency policy lifting the cube on 3 held-out scenes, each rollout a rerun recording.
"$bin/stack" demo --out "$REPO_ROOT/target-demo/rollouts"
"$bin/sim" bench --seconds 1
echo
"$bin/bus" bench "$@"
