#!/usr/bin/env bash
# How closed-loop success grows with training: every checkpoint a run kept (`policy train --keep-every N`,
# MODEL/steps/<step>/) and its final one, each evaluated with `stack eval --in-process` on the same held-out
# scenes, printed as a markdown table beside the validation loss at that step. In-process evaluation runs the
# chunk executor's schedule without the bus (seconds per episode instead of tens), and its success rates agree
# with the distributed stack's within their error bars. Each evaluation is kept in MODEL/curve/ and reused.
#
# usage: scripts/learning_curve.sh MODEL SAMPLER [TASK]   (EPISODES=50, SEED=0, BIN=dir as in compare.sh)
set -euo pipefail
source "$(dirname "$0")/env.sh"
model="${1:?usage: scripts/learning_curve.sh MODEL SAMPLER [TASK]}"
sampler="${2:?usage: scripts/learning_curve.sh MODEL SAMPLER [TASK]}"
task="${3:-lift_cube}"
episodes="${EPISODES:-50}"
seed="${SEED:-0}"
bin="$(stack_binaries)"
[ -f "$model/config.json" ] || { echo "$model is not a checkpoint (no config.json)" >&2; exit 1; }
mkdir -p "$model/curve"

checkpoints=()
if [ -d "$model/steps" ]; then
  for dir in "$model"/steps/*/; do
    [ -f "$dir/config.json" ] && checkpoints+=("${dir%/}")
  done
fi
checkpoints+=("$model")

for ckpt in "${checkpoints[@]}"; do
  step=$(python3 -c 'import json,sys; print(json.load(open(sys.argv[1]))["step"])' "$ckpt/config.json")
  summary="$model/curve/${task}_${sampler}_${step}_${seed}_${episodes}.json"
  if [ ! -f "$summary" ]; then
    echo "step $step: $episodes episodes of $task with $sampler" >&2
    "$bin/stack" eval --ckpt "$ckpt" --sampler "$sampler" --task "$task" --episodes "$episodes" \
      --seed "$seed" --out "$model/curve/${task}_${sampler}_${step}" --in-process | tail -n 1 >"$summary.part"
    mv "$summary.part" "$summary"
  fi
done

python3 - "$model" "$task" "$sampler" "$seed" "$episodes" <<'EOF'
import glob, json, os, sys
model, task, sampler, seed, episodes = sys.argv[1:]
report = os.path.join(model, "report.json")
validation = {}
if os.path.exists(report):
    validation = {s: v for s, v in json.load(open(report))["report"]["validation"]}
rows = []
for path in glob.glob(os.path.join(model, "curve", f"{task}_{sampler}_*_{seed}_{episodes}.json")):
    step = int(os.path.basename(path).split("_")[-3])
    rows.append((step, json.load(open(path))))
print(f"| step | success ({sampler}, {episodes} scenes of {task} from seed {seed}) | grasped the cube | validation loss |")
print("|---|---|---|---|")
for step, s in sorted(rows, key=lambda r: r[0]):
    loss = validation.get(step)
    print(f"| {step} | {s['successes']}/{s['episodes']} ({100 * s['success_rate']:.0f} % +- {100 * s['stderr']:.0f} %) "
          f"| {s['grasped']}/{s['episodes']} | {'-' if loss is None else f'{loss:.4f}'} |")
EOF
