#!/usr/bin/env python3
"""How the robot went past the obstacles of its terrain (and how far it climbed), from a
recording's ground truth.

  obstacle_check.py FILE.mcap TERRAIN.toml [--from-cycle N]

Prints JSON: the closest approach of any foot or torso corner to each obstacle (box footprint,
m), the start and end torso position, the height gained and the ground covered since cycle N
(default 7500, when launch.toml's walk starts), the largest |yaw| (deg), the
distance walked in the last
10 s, the end contact mask, the minimum NESM and whether the torso ever touched the ground.
"""
import json
import math
import sys
import tomllib

from mcap.reader import make_reader
from mcap_decode import Decoder


def box_distance(p, c, half):
    dx = max(abs(p[0] - c[0]) - half[0], 0.0)
    dy = max(abs(p[1] - c[1]) - half[1], 0.0)
    return math.hypot(dx, dy)


def main():
    path, terrain = sys.argv[1], sys.argv[2]
    since = int(sys.argv[sys.argv.index("--from-cycle") + 1]) if "--from-cycle" in sys.argv else 7500
    ref = None
    with open(terrain, "rb") as f:
        t = tomllib.load(f)
    boxes = [(o["class"], o["center"], [o["size"][0] / 2, o["size"][1] / 2]) for o in t.get("obstacle", [])]
    # torso corners in the torso frame (robot.toml: 2.4 x 1.2 m)
    corners = [(sx * 1.2, sy * 0.6) for sx in (1, -1) for sy in (1, -1)]
    closest = [math.inf] * len(boxes)
    first = last = None
    max_yaw = 0.0
    touched = stood = False
    track = []
    min_nesm = math.inf
    with open(path, "rb") as f:
        decode = Decoder()
        for schema, ch, m in make_reader(f).iter_messages(topics=["/hexmesh/plant/truth", "/hexmesh/est/terrain"]):
            d = decode(schema, ch, m)
            if ch.topic == "/hexmesh/est/terrain":
                if d["nesm_valid"] == 1 and d["header"]["seq"] > 8000:
                    min_nesm = min(min_nesm, d["nesm"])
                continue
            p, yaw = d["position"], d["rpy"][2]
            first = first or d
            if d["header"]["seq"] == since:
                ref = d
            last = d
            max_yaw = max(max_yaw, abs(math.degrees(yaw)))
            # the torso rests on the ground until it has stood up
            stood = stood or (d["torso_clearance"] > 0.15 and abs(d["torso_ground_force"]) < 1.0)
            touched = touched or (stood and d["torso_contact"] == 1)
            track.append((d["header"]["seq"], p[0], p[1]))
            c, s = math.cos(yaw), math.sin(yaw)
            pts = [(p[0] + c * x - s * y, p[1] + s * x + c * y) for x, y in corners]
            pts += [(q["x"], q["y"]) for q in d["foot_pos"]]
            for i, (_, bc, half) in enumerate(boxes):
                closest[i] = min(closest[i], min(box_distance(q, bc, half) for q in pts))
    end_seq = last["header"]["seq"]
    recent = [(x, y) for n, x, y in track if n >= end_seq - 10_000]
    print(json.dumps({
        "closest_m": {f"{k}@{c[0]},{c[1]}": round(v, 3) for (k, c, _), v in zip(boxes, closest)},
        "start": first["position"][:2],
        "end": last["position"][:2],
        "climb_m": last["position"][2] - (ref or first)["position"][2],
        "advance_m": math.dist(last["position"][:2], (ref or first)["position"][:2]),
        "max_abs_yaw_deg": max_yaw,
        "last_10s_m": math.hypot(recent[-1][0] - recent[0][0], recent[-1][1] - recent[0][1]),
        "end_contact_mask": last["contact_mask"],
        "torso_contact": touched,
        "min_nesm_m": min_nesm,
    }))


if __name__ == "__main__":
    main()
