#!/usr/bin/env bash
# Stops one leg worker of a realtime run for a while and prints the run's summary lines about
# the cycle: deadline misses, gather lateness, outages.
# usage: tools/stall-leg.sh LAUNCH.toml [LEG=2] [AT_S=7] [FOR_S=0.3] [DURATION_S=12]
# The launch file's domain is used to find the worker; binaries from target/release.
set -euo pipefail
launch=$1 leg=${2:-2} at=${3:-7} for=${4:-0.3} duration=${5:-12}
cd "$(dirname "$0")/.."
bin=${HX:-target/release}
domain=$(sed -n 's/^domain *= *"\([^"]*\)".*/\1/p' "$launch" | head -1)
out=$(mktemp -d)
"$bin/hexmesh" launch "$launch" --clock realtime --duration "$duration" \
    --summary-json "$out/summary.json" > "$out/out.txt" 2> "$out/err.txt" &
mesh=$!
sleep "$at"
pid=$("$bin/hexmesh" nodes --domain "$domain" | awk -F'\t' -v n="leg-ctrl-$leg" '$1 == n && $3 == "alive" {print $2}' | head -1)
kill -STOP "$pid"; sleep "$for"; kill -CONT "$pid"
wait "$mesh"
grep -E "cycles:|robot link|gather deadline|outages" "$out/out.txt"
echo "summary: $out/summary.json"
