#!/usr/bin/env bash
# The laptop's policy builds on `dataset` and `bus` alone: neither the simulator's physics (rapier3d) nor a
# viewer SDK (rerun) may be in `policy`'s dependency tree.
set -euo pipefail
source "$(dirname "$0")/env.sh"
cd "$REPO_ROOT"
tree=$(cargo tree -p policy --locked --edges normal,build --prefix none)
forbidden=$(grep -E '^(rapier3d|rerun|re_[a-z_]+|sim|replay) v' <<<"$tree" | sort -u || true)
if [[ -n "$forbidden" ]]; then
    echo "policy must not depend on these (move what it needs into dataset/ or bus/):" >&2
    echo "$forbidden" >&2
    exit 1
fi
echo "policy's dependency tree has no simulator, rerun or replay"
