# Sourced by the other scripts: one shared Cargo target dir outside the clone (reused across CI runs and
# clones), build parallelism for a 2-core machine.
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-/var/tmp/tidybot-target}"
export CARGO_TERM_COLOR="${CARGO_TERM_COLOR:-never}"
export CARGO_INCREMENTAL="${CARGO_INCREMENTAL:-0}"
# Zenoh's receive runtime with one worker lowered loopback round trips here (dependencies.md).
export ZENOH_RUNTIME="${ZENOH_RUNTIME:-(rx: (worker_threads: 1))}"
REPO_ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
export REPO_ROOT
