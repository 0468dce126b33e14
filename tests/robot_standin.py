#!/usr/bin/env python3
"""A robot controller that is not the plant, written from docs/protocol.md alone.

It sends state frames at 1 kHz from the robot's address to sensor-io, reads the command
frames that answer them, and prints a JSON report. Scenarios (one per run):

  robot_standin.py --bind 127.0.0.1:P --host 127.0.0.1:Q [--frames N] [--start-seq S]
                   [--restart-at K [--pause-ms M]] [--forge-at K] [--jump-at K --jump J]

  --start-seq S   the first seq (and robot_time_ns = S ms): a robot up for a long time
  --restart-at K  after K frames: silent for --pause-ms, then seq and robot time from 0 again
  --forge-at K    after K frames, one extra frame with seq 2^64-1 and a valid CRC
  --jump-at K     after K frames, seq and robot time jump J frames ahead and go on from there
  --jump-moves R  ... and from the jump on every leg's thigh joint reads R rad more (it moved)
  --mark-at K     the "after" phase starts at frame K (else at the first event)

The report counts, per phase ("before" the event, "after" it), the frames sent, the commands
received that answer them (same seq), and the commands with every leg held; and says after how
many frames of the new sequence the first answer came.
"""
import argparse
import json
import socket
import struct
import time
import zlib

MAGIC = b"HXMS"
VERSION = 2
KIND_STATE, KIND_COMMAND = 1, 2
STATE_PAYLOAD, COMMAND_PAYLOAD = 268, 80


def addr(s):
    h, p = s.rsplit(":", 1)
    return h, int(p)


def state_frame(seq, t_ns, q):
    """The 300-byte state frame (docs/protocol.md, "State payload")."""
    body = struct.pack("<4sHHIQQ", MAGIC, VERSION, KIND_STATE, STATE_PAYLOAD, seq, t_ns)
    body += struct.pack("<II", 0, 0)  # robot_flags, missed_commands
    body += struct.pack("<9f", 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 9.81)  # rpy, gyro, accel
    body += struct.pack("<2f", 20e6, 0.0)  # supply pressure, pump flow
    for leg in range(6):
        body += struct.pack("<3f", *q[leg])
        body += struct.pack("<3f", 0.3, 0.3, 0.3)  # cylinder positions
        body += struct.pack("<3f", 0.0, 0.0, 5800.0)  # foot force: standing, m g / 6
    assert len(body) == 28 + STATE_PAYLOAD
    return body + struct.pack("<I", zlib.crc32(body) & 0xFFFFFFFF)


def parse_command(b):
    if len(b) != 28 + COMMAND_PAYLOAD + 4 or b[:4] != MAGIC:
        return None
    if struct.unpack_from("<I", b, len(b) - 4)[0] != zlib.crc32(b[:-4]) & 0xFFFFFFFF:
        return None
    _, version, kind, plen, seq, t_ns = struct.unpack_from("<4sHHIQQ", b, 0)
    if version != VERSION or kind != KIND_COMMAND or plen != COMMAND_PAYLOAD:
        return None
    held, target_kind = struct.unpack_from("<IH", b, 28)
    legs = [struct.unpack_from("<3f", b, 36 + 12 * i) for i in range(6)]
    return seq, held, target_kind, legs


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bind", required=True, help="the robot's address")
    ap.add_argument("--host", required=True, help="sensor-io's address")
    ap.add_argument("--frames", type=int, default=3000)
    ap.add_argument("--start-seq", type=int, default=0)
    ap.add_argument("--restart-at", type=int)
    ap.add_argument("--pause-ms", type=float, default=300.0)
    ap.add_argument("--forge-at", type=int)
    ap.add_argument("--jump-at", type=int)
    ap.add_argument("--jump", type=int, default=1000)
    ap.add_argument("--jump-moves", type=float, default=0.0)
    ap.add_argument("--mark-at", type=int)
    a = ap.parse_args()

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(addr(a.bind))
    sock.setblocking(False)
    host = addr(a.host)
    q = [(0.0, 0.5, 1.0 + 0.01 * leg) for leg in range(6)]

    sent = {}  # seq -> phase
    phase = "before"
    answered = {"before": 0, "after": 0}
    held_all = {"before": 0, "after": 0}
    frames = {"before": 0, "after": 0}
    first_answer_after = None  # frames of the new sequence sent before its first answer
    first_unheld_after = None  # ... before its first answer that holds no leg
    new_sent = 0
    held_targets_match = True
    stray = 0
    seq, t_ns = a.start_seq, a.start_seq * 1_000_000
    start = begin = time.perf_counter()
    tick = 0

    def drain():
        nonlocal first_answer_after, first_unheld_after, held_targets_match, stray
        while True:
            try:
                b, _ = sock.recvfrom(2048)
            except BlockingIOError:
                return
            c = parse_command(b)
            if c is None or c[0] not in sent:
                stray += 1
                continue
            s, held, _, legs = c
            ph = sent.pop(s)
            answered[ph] += 1
            if held == 0x3F:
                held_all[ph] += 1
                if ph == "after" and a.restart_at is not None:
                    # held where it stands: the joints this robot reports
                    held_targets_match &= all(
                        abs(x - y) < 1e-6 for leg in range(6) for x, y in zip(legs[leg], q[leg])
                    )
            if ph == "after" and first_answer_after is None:
                first_answer_after = new_sent
            if ph == "after" and held == 0 and first_unheld_after is None:
                first_unheld_after = new_sent

    for k in range(a.frames):
        if a.mark_at is not None and k == a.mark_at:
            phase = "after"
        if a.restart_at is not None and k == a.restart_at:
            time.sleep(a.pause_ms / 1000.0)
            drain()
            sent.clear()
            seq, t_ns, phase = 0, 0, "after"
            # a rebooted controller paces from now (no burst to catch up)
            start, tick = time.perf_counter(), 0
        if a.jump_at is not None and k == a.jump_at:
            seq += a.jump
            t_ns += a.jump * 1_000_000
            phase = "after"
            q = [(q0, q1 + a.jump_moves, q2) for (q0, q1, q2) in q]
        if a.forge_at is not None and k == a.forge_at:
            sock.sendto(state_frame(2**64 - 1, t_ns, q), host)
            phase = "after"
        sock.sendto(state_frame(seq, t_ns, q), host)
        sent[seq] = phase
        frames[phase] += 1
        if phase == "after":
            new_sent += 1
        seq += 1
        t_ns += 1_000_000
        tick += 1
        # 1 kHz on the wall clock, answering drained while waiting
        while True:
            drain()
            left = start + tick / 1000.0 - time.perf_counter()
            if left <= 0:
                break
            time.sleep(min(left, 0.0002))
    deadline = time.perf_counter() + 0.05
    while time.perf_counter() < deadline:
        drain()
        time.sleep(0.001)
    print(json.dumps({
        "frames": frames,
        "answered": answered,
        "held_all": held_all,
        "first_answer_after": first_answer_after,
        "first_unheld_after": first_unheld_after,
        "held_targets_match": held_targets_match,
        "stray_datagrams": stray,
        "wall_s": time.perf_counter() - begin,
    }))


if __name__ == "__main__":
    main()
