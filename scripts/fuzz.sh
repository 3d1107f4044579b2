#!/usr/bin/env bash
# Coverage-guided fuzzing of every target in fuzz/ (libFuzzer, through libfuzzer-sys) on the stable toolchain:
# the SanitizerCoverage instrumentation cargo-fuzz would ask for, as plain -C flags, so no nightly is needed.
#
#   scripts/fuzz.sh [SECONDS] [TARGET ...]   each target for SECONDS (default 60), all targets by default
#
# Each target starts from its committed seed corpus (fuzz/corpus/<target>/, read only) and grows a working
# corpus under $FUZZ_WORK (default /var/tmp/tidybot-fuzz/<target>). Prints a table of executions and crashes per
# target; exits 1 if any target crashed (the crashing input is kept under $FUZZ_WORK/<target>/artifacts/).
set -euo pipefail
source "$(dirname "$0")/env.sh"
seconds="${1:-60}"
shift || true
# Its own target dir: the instrumented build shares nothing with the test command's.
export CARGO_TARGET_DIR="${FUZZ_TARGET_DIR:-/var/tmp/tidybot-fuzz-target}"
work="${FUZZ_WORK:-/var/tmp/tidybot-fuzz}"
export RUSTFLAGS="--cfg fuzzing -Cpasses=sancov-module -Cllvm-args=-sanitizer-coverage-level=4 \
-Cllvm-args=-sanitizer-coverage-inline-8bit-counters -Cllvm-args=-sanitizer-coverage-pc-table \
-Cllvm-args=-sanitizer-coverage-trace-compares -Cdebug-assertions -Coverflow-checks"
cd "$REPO_ROOT/fuzz"
if [ "$#" -gt 0 ]; then
  targets=("$@")
else
  mapfile -t targets < <(sed -n 's/^name = "\(.*\)"$/\1/p' Cargo.toml | grep -v '^tidybot-fuzz$')
fi
# With an explicit --target, RUSTFLAGS reach only the target's code, not build scripts and proc macros
# (which would fail to link without libFuzzer), as cargo-fuzz does it.
host="$(rustc -vV | sed -n 's/^host: //p')"
cargo build --release --locked --bins --target "$host" >&2
status=0
printf '%-22s %12s %10s %8s %8s\n' target executions exec/s corpus crashes
for target in "${targets[@]}"; do
  # A crash of an earlier run stays in its log; this run's artifacts are this run's crashes.
  rm -rf "$work/$target/artifacts"
  mkdir -p "$work/$target/corpus" "$work/$target/artifacts"
  log="$work/$target/fuzz.log"
  set +e
  "$CARGO_TARGET_DIR/$host/release/$target" "$work/$target/corpus" "corpus/$target" \
    -max_total_time="$seconds" -rss_limit_mb=2048 -max_len=65536 -print_final_stats=1 \
    -artifact_prefix="$work/$target/artifacts/" >"$log" 2>&1
  rc=$?
  set -e
  runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
  rate=$(sed -n 's/^stat::average_exec_per_sec: *//p' "$log" | tail -1)
  corpus=$(find "$work/$target/corpus" -type f | wc -l)
  crashes=$(find "$work/$target/artifacts" -type f | wc -l)
  printf '%-22s %12s %10s %8s %8s\n' "$target" "${runs:-?}" "${rate:-?}" "$corpus" "$crashes"
  if [ "$rc" -ne 0 ] || [ "$crashes" -ne 0 ]; then
    echo "  $target failed (exit $rc): see $log" >&2
    status=1
  fi
done
exit "$status"
