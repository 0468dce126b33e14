#!/usr/bin/env bash
# The recording's size and the recorder's CPU per second of robot time, two builds paired:
# realtime runs of launch.toml (the recorder on), alternating A and B.
#   tools/recording-cost.sh BIN_DIR_A BIN_DIR_B [PAIRS] [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
a=$1; b=$2; pairs=${3:-3}; secs=${4:-20}
out=$(mktemp -d)
for i in $(seq 1 "$pairs"); do
    for side in A B; do
        dir=$a; [ $side = B ] && dir=$b
        "$dir/hexmesh" launch launch.toml --duration "$secs" --domain "rc$i$side" \
            --record "$out/$i$side.mcap" --summary-json "$out/$i$side.json" > /dev/null 2>&1
        python3 - "$out/$i$side.json" "$out/$i$side.mcap" "$side" "$dir" <<'PY'
import json, os, sys
s = json.load(open(sys.argv[1])); robot_s = s["robot_s"]
mb = os.path.getsize(sys.argv[2]) / robot_s / 1e6
cpu = s["cpu_s"]["recorder"] / robot_s * 1e3
print(f"{sys.argv[3]} ({sys.argv[4]}): {mb:.2f} MB and {cpu:.1f} ms of recorder CPU per s of robot time, "
      f"{s['deadline_misses']} deadline misses, {s['recorder_gaps']} recorder gaps")
PY
    done
done
rm -rf "$out"
