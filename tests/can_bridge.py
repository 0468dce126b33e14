#!/usr/bin/env python3
"""An independent CAN tool between the plant and sensor-io, for the end-to-end tests.

Two python-can `slcan` buses (each over a socat pty pair): the plant's side and sensor-io's
side. Every frame is decoded with cantools from the DBC and re-encoded with cantools before it
is forwarded, so that sensor-io decodes frames an independent encoder made, and the valve
commands sensor-io sends are decoded by an independent decoder. Faults are injected towards
sensor-io at fixed cycles (garbage, an unknown id, a wrong length, an out-of-range value, a
leg node that stops). On SIGTERM it writes what it saw as JSON.

usage: can_bridge.py DBC PLANT_TTY HOST_TTY LOG READY_FILE [--silence LEG FROM TO]
"""
import json
import signal
import sys
import threading

import can
import cantools

dbc_path, plant_tty, host_tty, log_path, ready_path = sys.argv[1:6]
silence = None
if "--silence" in sys.argv:
    i = sys.argv.index("--silence")
    silence = (sys.argv[i + 1], int(sys.argv[i + 2]), int(sys.argv[i + 3]))

db = cantools.database.load_file(dbc_path)
plant = can.Bus(interface="slcan", channel=plant_tty, sleep_after_open=0)
host = can.Bus(interface="slcan", channel=host_tty, sleep_after_open=0)

lock = threading.Lock()
log = {"sensors": {}, "commands": {}, "injected": {}, "forwarded": 0, "dropped": 0}
stop = threading.Event()
# cycles counted by the plant's LF_CYLINDERS frames (one per cycle from cycle 0)
cycle = [-1]


def inject(kind, raw_line=None, msg=None):
    log["injected"][kind] = log["injected"].get(kind, 0) + 1
    if raw_line is not None:
        # below python-can: bytes straight onto sensor-io's serial line
        host.serialPortOrig.write(raw_line)
    else:
        host.send(msg)


def plant_to_host():
    while not stop.is_set():
        m = plant.recv(timeout=0.1)
        if m is None:
            continue
        d = db.get_message_by_frame_id(m.arbitration_id)
        sig = db.decode_message(m.arbitration_id, m.data, decode_choices=False)
        name = d.name
        leg = name.split("_")[0]
        if name == "LF_CYLINDERS":
            cycle[0] += 1
        n = cycle[0]
        with lock:
            if name.endswith("_CYLINDERS") or name.endswith("_FOOT_FORCE"):
                log["sensors"].setdefault(name, []).append(sig)
            drop = silence and leg == silence[0] and silence[1] <= n < silence[2] \
                and not name.endswith("_STATUS")
            if drop:
                log["dropped"] += 1
                continue
            if name == "RF_FOOT_FORCE" and n == 2300:
                # out of range: f_z raw 32000 > the DBC's 30000, instead of the real frame
                bad = dict(sig, f_z=32000)
                data = d.encode(bad, strict=False)
                inject("out_of_range", msg=can.Message(arbitration_id=d.frame_id, data=data, is_extended_id=False))
                continue
            host.send(can.Message(arbitration_id=d.frame_id, is_extended_id=False,
                                  data=d.encode(sig)))
            log["forwarded"] += 1
            if name == "LF_FOOT_FORCE":
                if n == 2000:
                    inject("garbage", raw_line=b"hello, not slcan\r")
                elif n == 2100:
                    inject("unknown_id", msg=can.Message(arbitration_id=0x555, data=[1, 2, 3, 4, 5, 6, 7, 8], is_extended_id=False))
                elif n == 2200:
                    inject("wrong_dlc", msg=can.Message(arbitration_id=d.frame_id, data=d.encode(sig)[:6], is_extended_id=False))


def host_to_plant():
    while not stop.is_set():
        m = host.recv(timeout=0.1)
        if m is None:
            continue
        d = db.get_message_by_frame_id(m.arbitration_id)
        sig = db.decode_message(m.arbitration_id, m.data, decode_choices=False)
        with lock:
            log["commands"].setdefault(d.name, []).append(sig)
        plant.send(can.Message(arbitration_id=d.frame_id, is_extended_id=False,
                               data=d.encode(sig)))


def finish(*_):
    stop.set()


signal.signal(signal.SIGTERM, finish)
signal.signal(signal.SIGINT, finish)
threads = [threading.Thread(target=f, daemon=True) for f in (plant_to_host, host_to_plant)]
for t in threads:
    t.start()
open(ready_path, "w").close()
while not stop.is_set():
    stop.wait(0.2)
for t in threads:
    t.join(timeout=1)
with lock:
    with open(log_path + ".tmp", "w") as f:
        json.dump(log, f)
import os  # noqa: E402
os.replace(log_path + ".tmp", log_path)
