#!/usr/bin/env python3
"""A faulty network between the robot and the host, as a UDP relay on the robot's side.

The robot stand-in sends its state frames to --standin-side; the relay forwards them to the
host from --robot-side (the robot's address as the host knows it) and passes the host's
command frames back. On the way to the host it damages the states as a bad link would, from
a frame's `seq` on (docs/protocol.md: seq at bytes 12..20):

  --fault SEQ:delay:MEAN_MS:JITTER_MS   each frame sent MEAN +- JITTER (uniform) ms late
  --fault SEQ:loss:P                    each frame lost with probability P
  --fault SEQ:duplicate:P               each frame sent twice with probability P
  --fault SEQ:reorder:P                 a frame held back and sent after the next, probability P
  --fault SEQ:outage:N                  the N frames from SEQ lost
  --fault SEQ:none                      no fault from SEQ on

A fault lasts until the next one. Seeded (--seed), so a run's faults are known: on SIGTERM it
prints a JSON report of what it did (frames received, forwarded, lost, duplicated, reordered).
Written because this kernel has no netem (CONFIG_NET_SCH_NETEM is not set).
"""
import argparse
import heapq
import json
import random
import select
import signal
import socket
import struct
import time


def addr(s):
    h, p = s.rsplit(":", 1)
    return h, int(p)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--robot-side", required=True, help="bind: the robot's address the host knows")
    ap.add_argument("--host", required=True, help="the host's (sensor-io's) address")
    ap.add_argument("--standin-side", required=True, help="bind: where the stand-in sends")
    ap.add_argument("--fault", action="append", default=[])
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()

    rng = random.Random(a.seed)
    faults = []
    for f in a.fault:
        seq, kind, *args = f.split(":")
        faults.append((int(seq), kind, [float(x) for x in args]))
    faults.sort(key=lambda f: f[0])

    to_host = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    to_host.bind(addr(a.robot_side))
    from_standin = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    from_standin.bind(addr(a.standin_side))
    host = addr(a.host)
    standin = None

    counts = {k: 0 for k in ("received", "forwarded", "lost", "duplicated", "reordered",
                             "outage_lost", "commands")}
    held = None  # a frame held back for reordering
    later = []  # (send time, n, frame): delayed frames
    n = 0
    stop = []
    signal.signal(signal.SIGTERM, lambda *_: stop.append(1))

    def fault_for(seq):
        cur = (0, "none", [])
        for f in faults:
            if f[0] <= seq:
                cur = f
        return cur

    def send(b, at):
        nonlocal n
        n += 1
        heapq.heappush(later, (at, n, b))

    while not stop:
        timeout = 0.05
        if later:
            timeout = max(0.0, min(timeout, later[0][0] - time.perf_counter()))
        try:
            ready, _, _ = select.select([to_host, from_standin], [], [], timeout)
        except InterruptedError:
            continue
        now = time.perf_counter()
        while later and later[0][0] <= now:
            _, _, b = heapq.heappop(later)
            to_host.sendto(b, host)
            counts["forwarded"] += 1
        if to_host in ready:
            b, _ = to_host.recvfrom(2048)
            counts["commands"] += 1
            if standin is not None:
                from_standin.sendto(b, standin)
        if from_standin not in ready:
            continue
        b, standin = from_standin.recvfrom(2048)
        counts["received"] += 1
        seq = struct.unpack_from("<Q", b, 12)[0] if len(b) >= 20 else 0
        start, kind, args = fault_for(seq)
        at = now
        if kind == "outage" and seq < start + args[0]:
            counts["outage_lost"] += 1
            continue
        if kind == "loss" and rng.random() < args[0]:
            counts["lost"] += 1
            continue
        if kind == "delay":
            at = now + (args[0] + rng.uniform(-args[1], args[1])) / 1000.0
        if held is not None:
            # the held frame goes right after this one
            send(b, at)
            send(held, at)
            held = None
            continue
        if kind == "reorder" and rng.random() < args[0]:
            held = b
            counts["reordered"] += 1
            continue
        send(b, at)
        if kind == "duplicate" and rng.random() < args[0]:
            send(b, at)
            counts["duplicated"] += 1
    while later:
        _, _, b = heapq.heappop(later)
        to_host.sendto(b, host)
        counts["forwarded"] += 1
    print(json.dumps(counts), flush=True)


if __name__ == "__main__":
    main()
