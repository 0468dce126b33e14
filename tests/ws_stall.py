#!/usr/bin/env python3
"""A Foxglove WebSocket client that subscribes to every channel and then stops reading.

  ws_stall.py HOST PORT SECONDS [--read]

Opens the connection (subprotocol foxglove.sdk.v1), reads the server's `serverInfo` and
`advertise` messages, subscribes to every advertised channel, then sleeps SECONDS without
reading a byte, so the server's queue for it fills. Prints {"channels": N, "subscribed": N}.
With --read it reads for SECONDS instead, a client that keeps up, and counts the data frames.
Written from RFC 6455 and the Foxglove WebSocket protocol, with the standard library only.
"""
import base64
import json
import os
import socket
import struct
import sys
import time


def frame(payload: bytes, opcode=1) -> bytes:
    """A masked client frame (RFC 6455 5.2)."""
    mask = os.urandom(4)
    n = len(payload)
    if n < 126:
        head = struct.pack("!BB", 0x80 | opcode, 0x80 | n)
    elif n < 65536:
        head = struct.pack("!BBH", 0x80 | opcode, 0x80 | 126, n)
    else:
        head = struct.pack("!BBQ", 0x80 | opcode, 0x80 | 127, n)
    return head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload))


def read_exact(s, n):
    out = b""
    while len(out) < n:
        chunk = s.recv(n - len(out))
        if not chunk:
            raise EOFError("connection closed")
        out += chunk
    return out


def read_frame(s):
    b0, b1 = read_exact(s, 2)
    n = b1 & 0x7F
    if n == 126:
        n = struct.unpack("!H", read_exact(s, 2))[0]
    elif n == 127:
        n = struct.unpack("!Q", read_exact(s, 8))[0]
    return b0 & 0x0F, read_exact(s, n)


def main(host, port, seconds, read=False):
    s = socket.create_connection((host, port), timeout=10)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall(
        (
            f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\n"
            "Sec-WebSocket-Version: 13\r\nSec-WebSocket-Protocol: foxglove.sdk.v1\r\n\r\n"
        ).encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        head += read_exact(s, 1)
    if b" 101 " not in head.split(b"\r\n")[0]:
        print(json.dumps({"error": head.decode(errors="replace")}))
        return 1
    channels = []
    deadline = time.time() + 5
    while time.time() < deadline:
        op, data = read_frame(s)
        if op == 1:
            msg = json.loads(data)
            if msg.get("op") == "advertise":
                channels += [c["id"] for c in msg["channels"]]
                break
    subs = [{"id": i + 1, "channelId": c} for i, c in enumerate(channels)]
    s.sendall(frame(json.dumps({"op": "subscribe", "subscriptions": subs}).encode()))
    frames = 0
    if read:
        end = time.time() + seconds
        while time.time() < end:
            op, _ = read_frame(s)
            frames += op == 2
    else:
        # the stall: the socket stays open, nothing more is read
        time.sleep(seconds)
    print(json.dumps({"channels": len(channels), "subscribed": len(subs), "frames": frames}))
    s.close()
    return 0


if __name__ == "__main__":
    if len(sys.argv) not in (4, 5) or sys.argv[4:] not in ([], ["--read"]):
        print(__doc__)
        sys.exit(2)
    sys.exit(main(sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), sys.argv[4:] == ["--read"]))
