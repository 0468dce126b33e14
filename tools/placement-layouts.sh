#!/usr/bin/env bash
# Realtime loop latency, misses, wake-ups and CPU of launch.toml under several CPU layouts:
#   tools/placement-layouts.sh [SECONDS] [REPEATS]      (default 15 s, 2 runs per layout)
# Each layout is launch.toml with `cpus` lines added; the recorder is off (the control path
# only). Prints one line per run: layout, loop p50/p99/p99.9 us, misses, wake-ups per cycle, CPU ms/s.
set -euo pipefail
cd "$(dirname "$0")/.."
SECS=${1:-15}
REPS=${2:-2}
BIN=target/release
dir=$(mktemp -d)
trap 'rm -rf "$dir"' EXIT
sed -e "s|robot = \"robot.toml\"|robot = \"$PWD/robot.toml\"|" \
    -e "s|net = \"posture-net.toml\"|net = \"$PWD/posture-net.toml\"|" \
    -e "s|terrain = \"terrain/|terrain = \"$PWD/terrain/|" \
    -e '/^cpus = /d' launch.toml > "$dir/base.toml"

# layout NAME MESH_CPUS [PROCESS=CPUS ...]   (PROCESS=CPUS:pin pins the instances)
layout() {
    local name=$1 mesh=$2
    shift 2
    local f="$dir/$name.toml"
    if [ -n "$mesh" ]; then
        sed "s|^cpu_wakeup_latency_us = 0.*|&\ncpus = [$mesh]|" "$dir/base.toml" > "$f"
    else
        cp "$dir/base.toml" "$f"
    fi
    for p in "$@"; do
        local proc=${p%%=*} cpus=${p#*=} pin=""
        if [[ $cpus == *:pin ]]; then cpus=${cpus%:pin}; pin='\npin_instances = true'; fi
        sed -i "s|^name = \"$proc\"$|&\ncpus = [$cpus]$pin|" "$f"
    done
    echo "$f"
}

run() {
    local name=$1 f=$2
    for r in $(seq "$REPS"); do
        "$BIN/hexmesh" launch "$f" --clock realtime --duration "$SECS" --no-record \
            --domain "layout_$name" --summary-json "$dir/s.json" > /dev/null 2>&1
        python3 - "$name" "$dir/s.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[2]))
l, c = s["latency_us"], max(s["cycles"], 1)
w = sum(v for k, v in s["wakeups"].items() if "launcher" not in k) / c
cpu = sum(v for k, v in s["cpu_s"].items()) / s["robot_s"] * 1000
print(f'{sys.argv[1]:<28} p50 {l["p50"]:6.0f}  p99 {l["p99"]:6.0f}  p99.9 {l["p999"]:6.0f}  misses {s["deadline_misses"]:5d}  wake-ups {w:5.2f}  cpu {cpu:5.0f} ms/s')
PY
    done
}

run unpinned "$(layout unpinned "")"
run all-on-cpu1 "$(layout all-on-cpu1 1)"
run all-on-cpu0 "$(layout all-on-cpu0 0)"
run plant-cpu0-mesh-cpu1 "$(layout plant-cpu0-mesh-cpu1 1 plant=0)"
run legs-split "$(layout legs-split "" leg-ctrl=0,1:pin)"
run io-legs-cpu1-rest-cpu0 "$(layout io-legs-cpu1-rest-cpu0 0 sensor-io=1 leg-ctrl=1 plant=1)"
