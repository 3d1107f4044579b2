#!/usr/bin/env bash
# The comparison report (docs/comparison_<task>.md) from nothing: 100 scripted-expert demonstrations, the
# `lite` DDPM baseline and EDM teacher (the same cosine schedule of TEACHER_SCHEDULE steps, stopped after
# TEACHER_STEPS; the two train at once, one thread each, logs in WORK/<model>.log), the consistency student
# distilled from the teacher for STUDENT_STEPS (of a STUDENT_SCHEDULE-step schedule, by default the same), then
# `stack compare` over EPISODES held-out scenes (SLOW_EPISODES of them for DDPM-100 and Heun, by default all).
# Every stage is skipped when its output is complete, and a stopped training run continues with --resume, so
# the whole thing can span sessions. On two cores (session 8): about 2 min for the 100 demonstrations; a
# teacher trains at 2.4 steps/s (batch 16) while the other trains beside it (4 steps/s alone), so
# TEACHER_SCHEDULE=3000 TEACHER_STEPS=3000 takes about 20 min; the student distils at 1.7 steps/s
# (STUDENT_STEPS=1000: 10 min). An evaluated lift_cube episode takes 8 to 30 s depending on the sampler; a
# cube_to_bin one about 25 s with the fast samplers, 1 to 2 min with DDPM-100 and Heun.
#
# usage: scripts/compare.sh [lift_cube|cube_to_bin]      (WORK=dir to keep the models elsewhere, BIN=dir for
# binaries copied from target/debug)
set -euo pipefail
source "$(dirname "$0")/env.sh"
cd "$REPO_ROOT"
task="${1:-lift_cube}"
work="${WORK:-/var/tmp/tidybot-compare/$task}"
episodes="${EPISODES:-50}"
slow_episodes="${SLOW_EPISODES:-$episodes}" # DDPM-100 and Heun: about 25x and 40x the time of CP-1 per chunk
teacher_steps="${TEACHER_STEPS:-500}"
teacher_schedule="${TEACHER_SCHEDULE:-1200}"
student_steps="${STUDENT_STEPS:-300}"
student_schedule="${STUDENT_SCHEDULE:-$student_steps}" # the student's cosine schedule, stopped after STUDENT_STEPS
# AFTER_SUCCESS_S: how long each demonstration goes on past success (teleop collect --after-success-s; the
# reports of sessions 7-9 were trained on demonstrations collected before it existed, i.e. 0).
# COMMAND_DELAY_TICKS: control ticks each demonstrated command waits before it takes effect (teleop collect
# --command-delay-ticks; 2 is the distributed stack's timing, 0 the default and every report so far).
# STUDENT_DROPOUT: the student's dropout (policy distill --dropout; 0 as in the `lite` preset, which a teacher
# trained before session 10 does not record: it says 0.2, the paper's value, which costs the lite student
# half its success).
keep_every="${KEEP_EVERY:-0}" # also keep the teachers' checkpoints of every this many steps (WORK/<model>/steps/)
# PREFIX_ROWS: train the EDM teacher (and so its student) with training-time real-time chunking
# (policy train --prefix-rows; docs/prefix_conditioning.md); the DDPM baseline is trained without.
prefix=()
[ -n "${PREFIX_ROWS:-}" ] && prefix=(--prefix-rows "$PREFIX_ROWS")
bin="$(stack_binaries)" # BIN=dir: binaries copied elsewhere, so a run of hours is not changed by rebuilds
mkdir -p "$work"

if [ ! -f "$work/demos/meta/info.json" ]; then
  "$bin/teleop" collect --expert --episodes 100 --task "$task" --seed 1000 --out "$work/demos" \
    --after-success-s "${AFTER_SUCCESS_S:-1}" --command-delay-ticks "${COMMAND_DELAY_TICKS:-0}"
fi

teacher() { # method, output directory
  if [ ! -f "$2/report.json" ]; then
    resume=()
    [ -f "$2/train_state.json" ] && resume=(--resume)
    given=()
    [ "$1" = edm ] && given=("${prefix[@]}")
    RAYON_NUM_THREADS=1 "$bin/policy" train --config lite --method "$1" --dataset "$work/demos" --out "$2" \
      --steps "$teacher_schedule" --batch-size 16 --lr 3e-4 --warmup-steps 100 --seed 1 \
      --validate-every 100 --checkpoint-every 100 --keep-every "$keep_every" --stop-after "$teacher_steps" \
      "${given[@]}" "${resume[@]}" >"$2.log" 2>&1
  fi
}
echo "training the DDPM baseline and the EDM teacher (logs: $work/ddpm.log, $work/teacher.log)"
teacher ddpm "$work/ddpm" &
ddpm_job=$!
teacher edm "$work/teacher" &
teacher_job=$!
wait "$ddpm_job" || { echo "DDPM training failed, see $work/ddpm.log" >&2; exit 1; }
wait "$teacher_job" || { echo "EDM teacher training failed, see $work/teacher.log" >&2; exit 1; }
if [ ! -f "$work/student/report.json" ]; then
  resume=()
  [ -f "$work/student/train_state.json" ] && resume=(--resume)
  "$bin/policy" distill --teacher "$work/teacher" --dataset "$work/demos" --out "$work/student" \
    --steps "$student_schedule" --stop-after "$student_steps" --batch-size 16 --lr 1e-4 --warmup-steps 30 --seed 2 \
    --dropout "${STUDENT_DROPOUT:-0}" --validate-every 100 --checkpoint-every 100 "${resume[@]}"
fi

# TRAIN_ONLY=1: stop here, with the models trained (the evaluations need a quiet machine; run them later).
if [ -n "${TRAIN_ONLY:-}" ]; then
  echo "trained: $work/ddpm $work/teacher $work/student"
  exit 0
fi

# N_ACTION_STEPS: rows of each chunk every method plays before the next (stack compare --n-action-steps;
# default the checkpoints' 8). Evaluations at another horizon go to their own directory.
horizon=()
eval_dir="$work/eval"
if [ -n "${N_ACTION_STEPS:-}" ]; then
  horizon=(--n-action-steps "$N_ACTION_STEPS")
  eval_dir="$work/eval_n$N_ACTION_STEPS"
fi
# COMPARE_ARGS: more `stack compare` flags, e.g. "--clock real" or "--clock real --split-hosts
# --link-delay-ms 50" (as root), with EVAL_DIR and REPORT naming where those evaluations and their report go.
read -ra more <<<"${COMPARE_ARGS:-}"
"$bin/stack" compare --ddpm "$work/ddpm" --teacher "$work/teacher" --student "$work/student" \
  --task "$task" --episodes "$episodes" --slow-episodes "$slow_episodes" --seed 0 --out "${EVAL_DIR:-$eval_dir}" \
  --report "${REPORT:-docs/comparison_$task.md}" "${horizon[@]}" "${more[@]}"
