#!/usr/bin/env bash
# Soak (issue 27): one long-lived lock-stepped evaluation of the committed student over the distributed stack
# (`stack eval --max-wall-s`, every episode recorded to .rrd by the recorder), beside a loop of scripted-expert
# collections appending to one dataset. Every 30 s it samples each process's resident memory (and its
# anonymous part), thread count and CPU time, and times a fixed piece of work (the machine's own speed); each
# finished recording's size and finishing time are noted (and the file removed, but for the first few, so a
# long soak does not fill the disk). At the end: scripts/soak_report.py prints the table (RSS growth and CPU
# per simulated second per process, .rrd bytes per step, wall time per simulated control period first against
# last tenth, raw and corrected for the machine's speed, the dataset verified by our reader and pyarrow) and
# writes OUT/report.md and OUT/report.json.
#
# usage: scripts/soak.sh HOURS [OUT]     (HOURS may be fractional; OUT defaults to /var/tmp/tidybot-soak;
#                                         BIN=dir for binaries copied from target/debug, so rebuilds during
#                                         a soak of hours change nothing)
set -euo pipefail
source "$(dirname "$0")/env.sh"
cd "$REPO_ROOT"
hours="${1:?usage: scripts/soak.sh HOURS [OUT]}"
out="${2:-/var/tmp/tidybot-soak}"
seconds=$(python3 -c "import sys; h = float(sys.argv[1]); assert h > 0; print(int(h * 3600))" "$hours")
bin="$(stack_binaries)"
rm -rf "$out"
mkdir -p "$out/eval" "$out/kept"
echo "soak for ${seconds} s into $out (binaries: $bin)"

# The stack: lock-stepped, so a loaded machine changes how long it takes, not what it does.
"$bin/stack" eval --ckpt checkpoints/lite-cp-lift-cube --sampler cp1 --n-action-steps 14 \
  --task lift_cube --episodes 100000000 --seed 3000000 --out "$out/eval" --max-wall-s "$seconds" \
  >"$out/eval.json" 2>"$out/eval.log" &
eval_pid=$!

# Demonstrations appended to one dataset, a fresh collecting process every minute.
(
  round=0
  while kill -0 "$eval_pid" 2>/dev/null; do
    "$bin/teleop" collect --expert --episodes 2 --task lift_cube --seed $((4000000 + 2 * round)) \
      --out "$out/data" >>"$out/collect.log" 2>&1 || echo "collect round $round failed" >>"$out/collect.log"
    round=$((round + 1))
    sleep 60
  done
) &
collect_pid=$!

stop() {
  kill "$eval_pid" "$collect_pid" 2>/dev/null || true
}
trap stop EXIT

# rss_anon_kb: anonymous memory alone (heap and mappings), where a leak shows; VmRSS also counts the
# binaries' code pages, which become resident as code paths first run.
# cpu_s: user + system CPU time so far (from /proc/PID/stat), so a process that slows as it runs shows.
echo "t_s,pid,process,rss_kb,threads,rss_anon_kb,cpu_s" >"$out/rss.csv"
echo "file,bytes,finished_s" >"$out/rrd.csv"
echo "t_s,probe_cpu_ms" >"$out/probe.csv"
start=$(date +%s)
# One line of rrd.csv: the file, its size and when it was finished (its mtime, s after the start).
note_recording() {
  stat -c '%n %s %.3Y' "$1" | awk -v start="$start" '{n = split($1, p, "/"); printf "%s,%s,%.3f\n", p[n], $2, $3 - start}' >>"$out/rrd.csv"
}
kept=0
while kill -0 "$eval_pid" 2>/dev/null; do
  now=$(($(date +%s) - start))
  for pid in "$eval_pid" $(pgrep -P "$eval_pid" || true); do
    rss=$(awk '/^VmRSS/ {print $2}' "/proc/$pid/status" 2>/dev/null || true)
    threads=$(awk '/^Threads/ {print $2}' "/proc/$pid/status" 2>/dev/null || true)
    anon=$(awk '/^RssAnon/ {print $2}' "/proc/$pid/status" 2>/dev/null || true)
    # Fields 14 and 15 of stat (after the parenthesised name, which may hold spaces), in clock ticks.
    cpu=$(sed 's/^.*) //' "/proc/$pid/stat" 2>/dev/null | awk -v hz="$(getconf CLK_TCK)" '{printf "%.2f", ($12 + $13) / hz}' || true)
    name=$(cat "/proc/$pid/comm" 2>/dev/null || true)
    [ -n "$rss" ] && echo "$now,$pid,$name,$rss,$threads,$anon,$cpu" >>"$out/rss.csv"
  done
  # Recordings untouched for 10 s are finished: noted, then removed (the first five kept).
  while IFS= read -r -d '' rrd; do
    note_recording "$rrd"
    if [ "$kept" -lt 5 ]; then
      mv "$rrd" "$out/kept/"
      kept=$((kept + 1))
    else
      rm -f "$rrd"
    fi
  done < <(find "$out/eval" -maxdepth 1 -name '*.rrd' -not -newermt "@$(($(date +%s) - 10))" -print0 | sort -z)
  # The machine's speed: the CPU time (not wall time, so waiting for a core does not count) of one fixed
  # piece of work. A VM's host and its other tenants change it by 15 % within an hour here, every process
  # alike; soak_report.py corrects the period drift for it.
  probe=$(python3 -c 'import time
t = time.process_time()
s = 0
for i in range(1_000_000):
    s += i * i
print(round((time.process_time() - t) * 1e3, 3))' 2>/dev/null || true)
  [ -n "$probe" ] && echo "$now,$probe" >>"$out/probe.csv"
  sleep 30
done
wait "$eval_pid" || { echo "stack eval failed, see $out/eval.log" >&2; exit 1; }
kill "$collect_pid" 2>/dev/null || true
wait "$collect_pid" 2>/dev/null || true
trap - EXIT
for rrd in "$out"/eval/*.rrd; do
  [ -e "$rrd" ] || continue
  note_recording "$rrd"
done
"$bin/replay" verify "$out/data" >"$out/verify.json" 2>"$out/verify.log" || echo '{"ok": false}' >"$out/verify.json"
python3 scripts/soak_report.py "$out"
