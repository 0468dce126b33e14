#!/usr/bin/env bash
# Wake-ups per cycle of every mesh process over seconds 4-9 of a 12 s realtime walk:
#   tools/mesh-wakeups.sh [BIN_DIR] [LAUNCH]   (default target/release, launch.toml)
# Voluntary context switches from /proc/PID/status (start-up excluded), 5000 cycles.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${1:-target/release}
LAUNCH=${2:-launch.toml}
log=$(mktemp)
"$BIN/hexmesh" launch "$LAUNCH" --clock realtime --duration 12 --domain meshwake --no-record \
    > "$log" 2>&1 &
L=$!
sleep 4
pids=$(pgrep -P $L)
declare -A c1
for p in $pids; do c1[$p]=$(awk '/^voluntary_ctxt_switches/ {print $2}' "/proc/$p/status"); done
sleep 5
total=0
for p in $pids; do
    c2=$(awk '/^voluntary_ctxt_switches/ {print $2}' "/proc/$p/status")
    name=$(tr '\0' ' ' < "/proc/$p/cmdline" | awk '{n=$1; sub(".*/", "", n); print n ($2 == "--leg" ? " " $3 : "")}')
    d=$(( c2 - ${c1[$p]} ))
    total=$(( total + d ))
    printf '%-14s %5.2f per cycle\n' "$name" "$(echo "$d / 5000" | bc -l)"
done
printf '%-14s %5.2f per cycle\n' "mesh" "$(echo "$total / 5000" | bc -l)"
wait $L
grep "deadline misses" "$log"
rm -f "$log"
