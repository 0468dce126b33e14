#!/usr/bin/env bash
# Paired realtime runs of launch.toml without and with the live view (launch --foxglove, a
# client reading every channel): deadline misses, held leg-cycles, the view's CPU.
#   tools/view-pairs.sh [PAIRS] [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
pairs=${1:-3}; secs=${2:-20}
bin=target/release/hexmesh
out=$(mktemp -d)
for i in $(seq 1 "$pairs"); do
    for mode in off on; do
        args=(launch launch.toml --duration "$secs" --no-record --domain "vp$i$mode" --summary-json "$out/$i$mode.json")
        if [ $mode = on ]; then
            args+=(--foxglove 127.0.0.1:48790)
            (sleep 3; python3 tests/ws_stall.py 127.0.0.1 48790 $((secs - 4)) --read > "$out/$i.client" || true) &
        fi
        "$bin" "${args[@]}" > /dev/null 2>&1
        wait
        python3 - "$out/$i$mode.json" "$mode" "$secs" "$out/$i.client" <<'PY'
import json, sys
s = json.load(open(sys.argv[1])); mode = sys.argv[2]; secs = float(sys.argv[3])
view = s["cpu_s"].get("view")
client = json.load(open(sys.argv[4])) if mode == "on" else {}
print(f"view {mode:3}  misses {s['deadline_misses']:4}  held {s['held_leg_cycles']:4}  "
      f"view CPU {'-' if view is None else f'{view / secs * 1e3:.1f} ms/s'}  "
      f"client frames {client.get('frames', '-')}")
PY
    done
done
rm -rf "$out"
