#!/usr/bin/env bash
# The Zenoh tunnel's cost and figures (docs/tunnel.md), as root: the control host's mesh in one
# network namespace, the base station's tunnel in another, a veth pair between them
# (198.18.250.0/30). Paired realtime runs of launch.toml with the tunnel off and on (the shipped
# block of launch.toml switched on), then the link down for 2 s mid-run, tunnel off and on.
#   tools/tunnel-bench.sh [PAIRS] [SECONDS]
# TUNNEL_CPUS=0 pins the tunnel to those CPUs (`cpus = [0]` in its [[process]]).
# Prints one line per run: deadline misses, the tunnel's CPU, what the base station received.
set -euo pipefail
cd "$(dirname "$0")/.."
pairs=${1:-2}
secs=${2:-20}
bin=target/release
[ -x $bin/hexmesh-tunnel ] || { echo "build first: cargo build --release --workspace" >&2; exit 1; }
dir=$(mktemp -d /tmp/tunnel-bench.XXXX)
ctl=hxb-ctl base=hxb-base
cleanup() {
    pkill -f "hexmesh-tunnel --base --domain tb_base" 2>/dev/null || true
    ip netns del $ctl 2>/dev/null || true
    ip netns del $base 2>/dev/null || true
}
trap cleanup EXIT
cleanup
ip netns add $ctl && ip netns add $base
ip link add hxbc netns $ctl type veth peer name hxbb netns $base
ip -n $ctl addr add 198.18.250.1/30 dev hxbc && ip -n $base addr add 198.18.250.2/30 dev hxbb
for n in $ctl $base; do ip -n $n link set lo up; done
ip -n $ctl link set hxbc up && ip -n $base link set hxbb up

# launch files: the repository's, absolute paths, the tunnel block off / on
python3 - "$dir" <<'EOF'
import sys, os
d = sys.argv[1]; root = os.getcwd() + "/"
s = open("launch.toml").read()
s = (s.replace('robot = "robot.toml"', f'robot = "{root}robot.toml"')
      .replace('net = "posture-net.toml"', f'net = "{root}posture-net.toml"')
      .replace('terrain = "terrain/', f'terrain = "{root}terrain/')
      .replace('domain = ""', 'domain = "tb"'))
open(f"{d}/off.toml", "w").write(s)
out, on = [], False
for l in s.split("\n"):
    if l == "# [[process]]":
        on = True
    if on and (l.startswith("# ") or l == "#"):
        l = l[2:]
        if l.startswith("listen = "):
            l = 'listen = ["tcp/198.18.250.1:7447"]'
        if l.startswith('binary = "hexmesh-tunnel"') and os.environ.get("TUNNEL_CPUS"):
            l += f'\ncpus = [{os.environ["TUNNEL_CPUS"]}]'
        out.append(l)
        on = l != "]"
        continue
    on = False
    out.append(l)
open(f"{d}/on.toml", "w").write("\n".join(out))
EOF

report() { # summary.json [base.json]
    python3 - "$@" <<'EOF'
import json, sys
s = json.load(open(sys.argv[1]))
line = f"cycles {s['cycles']}  misses {s['deadline_misses']}  loop p99 {s['latency_us'].get('p99', 0):.0f} us"
cpu = s.get("cpu_s", {})
if "tunnel" in cpu:
    line += f"  tunnel cpu {cpu['tunnel'] / s['wall_s'] * 100:.1f} %"
if len(sys.argv) > 2:
    b = json.load(open(sys.argv[2]))["topics"]
    got = sum(v["received"] for v in b.values())
    lost = sum(v["lost"] for v in b.values())
    t = b["hexmesh/est/terrain"]
    line += (f"  base: {got} samples, {lost} lost; est/terrain {t['received']} got {t['lost']} lost,"
             f" latency p50 {t['latency']['p50_us']:.0f} p99 {t['latency']['p99_us']:.0f} us,"
             f" longest silence {t['longest_silence_ms']:.0f} ms")
print(line)
EOF
}

run() { # off|on tag [fault]
    local what=$1 tag=$2 fault=${3:-}
    if [ "$what" = on ]; then
        HEXMESH_IOX2_ROOT=$dir/base-root ip netns exec $base $bin/hexmesh-tunnel --base \
            --domain tb_base --connect tcp/198.18.250.1:7447 --stats $dir/$tag-base.json \
            > $dir/$tag-base.log 2>&1 &
    fi
    ip netns exec $ctl $bin/hexmesh launch $dir/$what.toml --clock realtime --duration "$secs" \
        --no-record --summary-json $dir/$tag.json > $dir/$tag.log 2>&1 &
    local mesh=$!
    if [ -n "$fault" ]; then
        sleep $((secs / 2))
        ip -n $ctl link set hxbc down; sleep 2; ip -n $ctl link set hxbc up
    fi
    wait $mesh
    if [ "$what" = on ]; then
        sleep 1.5
        pkill -TERM -f "hexmesh-tunnel --base --domain tb_base" || true
        sleep 1
        echo "$tag: $(report $dir/$tag.json $dir/$tag-base.json)"
    else
        echo "$tag: $(report $dir/$tag.json)"
    fi
}

echo "# $(git rev-parse --short HEAD), ${secs} s per run, tunnel on CPUs ${TUNNEL_CPUS:-any}, files in $dir"
for i in $(seq "$pairs"); do
    run off off-$i
    run on on-$i
done
run off fault-off fault
run on fault-on fault
