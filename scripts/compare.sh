#!/usr/bin/env bash
# The comparison report (docs/comparison_<task>.md) from nothing: 100 scripted-expert demonstrations, the
# `lite` DDPM baseline and EDM teacher (the same schedule: 1200-step cosine, stopped after TEACHER_STEPS),
# the consistency student distilled from the teacher, then `stack compare` over EPISODES held-out scenes.
# Every stage is skipped when its output is complete, and a stopped training run continues with --resume, so
# the whole thing can span sessions. On two cores (session 7, with the inference kernels): about 2 min for
# the 100 demonstrations, 7 to 9 min per teacher and 8 min for the student on one thread each, and for
# cube_to_bin about 25 s per evaluated episode with the fast samplers, 1 to 2 min with DDPM-100 and Heun.
#
# usage: scripts/compare.sh [lift_cube|cube_to_bin]      (WORK=dir to keep the models elsewhere)
set -euo pipefail
source "$(dirname "$0")/env.sh"
cd "$REPO_ROOT"
task="${1:-lift_cube}"
work="${WORK:-/var/tmp/tidybot-compare/$task}"
episodes="${EPISODES:-50}"
slow_episodes="${SLOW_EPISODES:-$episodes}" # DDPM-100 and Heun: about 25x and 40x the time of CP-1 per chunk
teacher_steps="${TEACHER_STEPS:-500}"
cargo test --workspace --locked --no-run # the binaries, with the test command's features (README)
bin="$CARGO_TARGET_DIR/debug"
mkdir -p "$work"

if [ ! -f "$work/demos/meta/info.json" ]; then
  "$bin/teleop" collect --expert --episodes 100 --task "$task" --seed 1000 --out "$work/demos"
fi

teacher() { # method, output directory
  if [ ! -f "$2/report.json" ]; then
    resume=()
    [ -f "$2/train_state.json" ] && resume=(--resume)
    "$bin/policy" train --config lite --method "$1" --dataset "$work/demos" --out "$2" \
      --steps 1200 --batch-size 16 --lr 3e-4 --warmup-steps 100 --seed 1 \
      --validate-every 100 --checkpoint-every 100 --stop-after "$teacher_steps" "${resume[@]}"
  fi
}
teacher ddpm "$work/ddpm"
teacher edm "$work/teacher"
if [ ! -f "$work/student/report.json" ]; then
  resume=()
  [ -f "$work/student/train_state.json" ] && resume=(--resume)
  "$bin/policy" distill --teacher "$work/teacher" --dataset "$work/demos" --out "$work/student" \
    --steps 300 --batch-size 16 --lr 1e-4 --warmup-steps 30 --seed 2 \
    --validate-every 100 --checkpoint-every 100 "${resume[@]}"
fi

"$bin/stack" compare --ddpm "$work/ddpm" --teacher "$work/teacher" --student "$work/student" \
  --task "$task" --episodes "$episodes" --slow-episodes "$slow_episodes" --seed 0 --out "$work/eval" --report "docs/comparison_$task.md"
