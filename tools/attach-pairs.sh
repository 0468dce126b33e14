#!/usr/bin/env bash
# What attaching a tap to a running mesh costs its 1 kHz loops: paired realtime walks of
# launch.toml without and with `hexmesh record` attaching 7 s in (for 3 s): deadline misses,
# the loop's largest latency, and the allocations the loops made after their warm-up.
#   tools/attach-pairs.sh [PAIRS] [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
pairs=${1:-3}; secs=${2:-15}
bin=target/release/hexmesh
out=$(mktemp -d)
for i in $(seq 1 "$pairs"); do
    for mode in off on; do
        if [ $mode = on ]; then
            (sleep 7; "$bin" record --domain "ap$i$mode" --duration 3 --output "$out/tap$i.mcap" > /dev/null 2>&1 || true) &
        fi
        "$bin" launch launch.toml --duration "$secs" --no-record --domain "ap$i$mode" \
            --summary-json "$out/$i$mode.json" > /dev/null 2>&1
        wait
        python3 - "$out/$i$mode.json" "$mode" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
allocs = sum(v[1] for v in s["steady_allocations"].values())
print(f"tap {sys.argv[2]:3}  misses {s['deadline_misses']:3}  held {s['held_leg_cycles']:3}  "
      f"loop max {s['latency_us'].get('max', float('nan')):.0f} us  loop allocations {allocs}")
PY
    done
done
rm -rf "$out"
