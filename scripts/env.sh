# Sourced by the other scripts: one shared Cargo target dir outside the clone (reused across CI runs and
# clones), build parallelism for a 2-core machine.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-/var/tmp/tidybot-target}"
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"
export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"
# Zenoh's receive runtime with one worker lowered loopback round trips here (docs/spec/dependencies.md).
export ZENOH_RUNTIME="${ZENOH_RUNTIME:-(rx: (worker_threads: 1))}"
REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export REPO_ROOT
# Cargo fingerprints workspace crates relative to the workspace root, so after another checkout (a CI clone)
# built into the shared target dir, this checkout's older sources look up to date, and the test binaries keep
# the other checkout's compile-time paths (env!("CARGO_MANIFEST_DIR")), which may be gone by then. When the
# last checkout to use the target dir was another one, touching this one's tracked files makes Cargo rebuild
# the workspace crates (the dependencies stay built).
last_checkout="$CARGO_TARGET_DIR/.last-checkout"
if [ "$(cat "$last_checkout" 2>/dev/null || echo "$REPO_ROOT")" != "$REPO_ROOT" ]; then
  (cd "$REPO_ROOT" && git ls-files -z | xargs -0 touch -c) || true
fi
mkdir -p "$CARGO_TARGET_DIR" && echo "$REPO_ROOT" >"$last_checkout"
unset last_checkout

# Where the stack's binaries are: $BIN when set (copies that rebuilds leave alone, for runs of hours), else
# target/debug, built first with the test command's features (README).
stack_binaries() {
  if [ -n "${BIN:-}" ]; then
    echo "$BIN"
  else
    (cd "$REPO_ROOT" && cargo test --workspace --locked --no-run >&2) && echo "$CARGO_TARGET_DIR/debug"
  fi
}
