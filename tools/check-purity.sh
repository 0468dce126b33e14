#!/usr/bin/env bash
# The service libraries, the plant and the one-process run build without the shells'
# dependencies (issue 34 item 7): no iceoryx2 runtime, no command line, no signal handler, no
# hexmesh-mesh. Each shell (src/main.rs) is behind the package's default feature `shell`.
#   1. their dependency trees without default features hold none of those crates;
#   2. they build, and lint clean, that way.
set -euo pipefail
cd "$(dirname "$0")/.."
libs=(hexmesh-sensor-io hexmesh-estimator hexmesh-planner hexmesh-leg-ctrl hexmesh-recorder
    hexmesh-hexsim hexmesh-sim hexmesh-ipc-types hexmesh-config hexmesh-robot hexmesh-protocol
    hexmesh-can hexmesh-cycle hexmesh-stats hexmesh-alloc-count)
shell='^(iceoryx2|clap|ctrlc|hexmesh-mesh|tracing-subscriber) v'
bad=0
for p in "${libs[@]}"; do
    found=$(cargo tree -p "$p" --no-default-features -e normal,build --prefix none -f '{p}' |
        grep -E "$shell" | sort -u || true)
    if [ -n "$found" ]; then
        echo "check-purity: $p (no default features) depends on a shell's crate:" >&2
        echo "$found" | sed 's/^/  /' >&2
        bad=1
    fi
done
[ "$bad" = 0 ] || exit 1
args=()
for p in "${libs[@]}"; do args+=(-p "$p"); done
cargo clippy --release --no-default-features --lib "${args[@]}" -- -D warnings
echo "check-purity: ${#libs[@]} libraries build without iceoryx2, clap, ctrlc and hexmesh-mesh"
