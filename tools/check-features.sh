#!/usr/bin/env bash
# Every crate that `hexmesh` (the README's `cargo run`), the launcher's build of the mesh's
# binaries and the workspace (the test command) share must resolve the same features, or one of
# them compiles it a second time (issue 38). Reads the lock file only: nothing is built.
#   tools/check-features.sh             compare the features (before a build)
#   tools/check-features.sh --no-build  after the test command: fail if `hexmesh` or the
#                                       launcher's build of the mesh's binaries compiles anything
set -euo pipefail
cd "$(dirname "$0")/.."
tree() {
    cargo tree "$@" -e normal,build -f '{p}|{f}' --prefix none 2>/dev/null |
        sed 's/ (\*)//; s/ (proc-macro)//' | sort -u
}
mesh=(-p hexmesh -p hexmesh-sensor-io -p hexmesh-estimator -p hexmesh-planner
    -p hexmesh-leg-ctrl -p hexmesh-recorder -p hexmesh-hexsim)
if [ "${1:-}" = --no-build ]; then
    rebuilt=$( (cargo build --release -p hexmesh && cargo build --release "${mesh[@]}") 2>&1 |
        grep -E '^ *Compiling' || true)
    if [ -n "$rebuilt" ]; then
        echo "check-features: after the test command, cargo run --release compiles again:" >&2
        echo "$rebuilt" >&2
        exit 1
    fi
    echo "check-features: after the test command, cargo run --release compiles nothing"
    exit 0
fi
workspace=$(tree --workspace -e dev)
bad=0
for set in "-p hexmesh" "${mesh[*]}"; do
    # shellcheck disable=SC2086
    diff=$(join -t '|' <(tree $set) <(echo "$workspace") | awk -F '|' '$2 != $3')
    if [ -n "$diff" ]; then
        echo "check-features: \`cargo build $set\` and the workspace resolve different features:" >&2
        echo "$diff" | awk -F '|' '{printf "  %s: [%s] against [%s]\n", $1, $2, $3}' >&2
        bad=1
    fi
done
if [ "$bad" = 1 ]; then
    echo "check-features: add the workspace's features to workspace-hack/Cargo.toml (cargo hakari generate, or by hand below its section where hakari misses them)" >&2
    exit 1
fi
echo "check-features: hexmesh, the mesh's binaries and the workspace resolve the same features"
