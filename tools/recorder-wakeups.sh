#!/usr/bin/env bash
# The recorder's wake-ups and CPU over seconds 5-10 of a 12 s realtime walk of launch.toml:
#   tools/recorder-wakeups.sh [BIN_DIR]   (default target/release)
# Voluntary context switches from /proc/PID/status, CPU (utime + stime) from /proc/PID/stat.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release}
"$BIN/hexmesh" launch launch.toml --clock realtime --duration 12 --domain recwake \
    --record "/tmp/recwake-$$.mcap" > "/tmp/recwake-$$.log" 2>&1 &
L=$!
sleep 5
P=$(pgrep -f "$BIN/recorder" | head -1)
c1=$(awk '/^voluntary_ctxt_switches/ {print $2}' "/proc/$P/status")
t1=$(awk '{print $14 + $15}' "/proc/$P/stat")
sleep 5
c2=$(awk '/^voluntary_ctxt_switches/ {print $2}' "/proc/$P/status")
t2=$(awk '{print $14 + $15}' "/proc/$P/stat")
hz=$(getconf CLK_TCK)
echo "recorder: $(( (c2 - c1) / 5 )) wake-ups/s, $(( (t2 - t1) * 1000 / hz / 5 )) ms/s of CPU"
wait $L
grep "deadline misses" "/tmp/recwake-$$.log"
rm -f "/tmp/recwake-$$.mcap" "/tmp/recwake-$$.log"
