#!/usr/bin/env python3
"""Compares what the independent CAN tool (can_bridge.py) saw with a hexmesh recording.

  can_check.py BRIDGE_LOG.json RECORDING.mcap LEG_NAME...

Sensors: the k-th cylinder and foot-force frame of a leg belongs to cycle k (the plant sends
one per cycle from cycle 0); sensor-io's robot/state of that cycle must hold the values
cantools decoded (to the DBC's resolution), unless the state flags the leg's CAN data as
faulty. Commands: the k-th valve command frame of a leg must carry cycle k's counter and, when
not held, the joint targets the leg worker commanded in that cycle. Prints a JSON report.
"""
import json
import sys

from mcap.reader import make_reader
from mcap_decode import Decoder

LEGS = ["LF", "LM", "LR", "RF", "RM", "RR"]
log = json.load(open(sys.argv[1]))
names = sys.argv[3:]
idx = {n: LEGS.index(n) for n in names}
states, commands = {}, {n: {} for n in names}
with open(sys.argv[2], "rb") as f:
    decode = Decoder()
    for schema, ch, m in make_reader(f).iter_messages():
        if ch.topic == "/hexmesh/robot/state":
            s = decode(schema, ch, m)
            states[s["header"]["seq"]] = s
        for n in names:
            if ch.topic == f"/hexmesh/ctrl/leg/{idx[n]}/command":
                c = decode(schema, ch, m)
                commands[n][c["header"]["seq"]] = c["q_target"]

r = {"states": len(states), "legs": {}}
for n in names:
    leg = idx[n]
    cyl = log["sensors"].get(f"{n}_CYLINDERS", [])
    force = log["sensors"].get(f"{n}_FOOT_FORCE", [])
    cmds = log["commands"].get(f"{n}_VALVE_CMD", [])
    e = {"sensor_cycles": 0, "faulty_cycles": 0, "max_err_x": 0.0, "max_err_f": 0.0,
         "command_cycles": 0, "held_commands": 0, "max_err_q": 0.0, "counter_mismatches": 0,
         "cylinder_frames": len(cyl), "force_frames": len(force), "command_frames": len(cmds)}
    for k, (c, fo) in enumerate(zip(cyl, force)):
        s = states.get(k)
        if s is None:
            continue
        if c["counter"] != k % 256 or fo["counter"] != k % 256:
            e["counter_mismatches"] += 1
        if s["can_faults"] & (1 << leg):
            e["faulty_cycles"] += 1
            continue
        g = s["legs"][leg]
        ex = max(abs(a - b) for a, b in zip(g["cylinder"], [c["x_hip"], c["x_thigh"], c["x_knee"]]))
        ef = max(abs(a - b) for a, b in zip(g["foot_force_xyz"], [fo["f_x"], fo["f_y"], fo["f_z"]]))
        e["max_err_x"] = max(e["max_err_x"], ex)
        e["max_err_f"] = max(e["max_err_f"], ef)
        e["sensor_cycles"] += 1
    for k, c in enumerate(cmds):
        if c["counter"] != k % 256:
            e["counter_mismatches"] += 1
        if c["held"]:
            e["held_commands"] += 1
            continue
        q = commands[n].get(k)
        if q is None:
            continue
        eq = max(abs(a - b) for a, b in zip(q, [c["q_hip"], c["q_thigh"], c["q_knee"]]))
        e["max_err_q"] = max(e["max_err_q"], eq)
        e["command_cycles"] += 1
    r["legs"][n] = e
print(json.dumps(r))
