#!/usr/bin/env python3
"""Where the dragged stances travel, from a recording with ground truth.

  drag.py FILE.mcap

A stance is one contact of a foot (touch-down to lift-off, from the truth's contact mask; a
break of under 20 cycles does not end it), as in `hexmesh review`'s "dragged" count. For each stance whose foot travelled more than 2 cm
from its touch-down point, prints the leg, the cycle it began, its travel, and the horizontal
path length the foot covered in each planned phase of the leg command (the phase in which the
foot moved), with the largest true vertical force in that phase. Then the totals by phase over
all dragged stances.
"""
import collections
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tests"))
from mcap.reader import make_reader  # noqa: E402
from mcap_decode import Decoder  # noqa: E402

PHASES = {0: "swing", 1: "transition", 2: "support", 3: "hold", 4: "stand", None: "none"}
DRAGGED_M = 0.02
BREAK_CYCLES = 20  # a shorter break is the same stance (hexsim/src/feet.rs)


def main():
    decode = Decoder()
    topics = ["/hexmesh/plant/truth"] + [f"/hexmesh/ctrl/leg/{l}/command" for l in range(6)]
    truth, phase = {}, {}
    with open(sys.argv[1], "rb") as f:
        for schema, ch, m in make_reader(f).iter_messages(topics=topics):
            d = decode(schema, ch, m)
            n = d["header"]["seq"]
            if ch.topic.endswith("truth"):
                truth[n] = (d["contact_mask"], d["foot_pos"], d["foot_force"])
            else:
                phase[(d["leg"], n)] = d["phase"]
    totals = collections.Counter()
    dragged = 0
    for leg in range(6):
        start, at, prev, travel, off = None, None, None, 0.0, 0
        path, fmax = collections.Counter(), collections.Counter()

        def end(n):
            nonlocal dragged
            if travel > DRAGGED_M:
                dragged += 1
                parts = ", ".join(
                    f"{PHASES[p]} {path[p] * 100:.1f} cm (max {fmax[p] / 1000:.1f} kN)"
                    for p in sorted(path, key=lambda p: -path[p])
                )
                print(f"leg {leg} cycles {start}-{n}: travel {travel * 100:.1f} cm; {parts}")
                for p, v in path.items():
                    totals[PHASES[p]] += v

        for n in sorted(truth):
            mask, pos, force = truth[n]
            p = pos[leg]
            if mask & (1 << leg):
                off = 0
                if start is None:
                    start, at, prev, travel = n, (p["x"], p["y"]), (p["x"], p["y"]), 0.0
                    path, fmax = collections.Counter(), collections.Counter()
                ph = phase.get((leg, n))
                path[ph] += math.hypot(p["x"] - prev[0], p["y"] - prev[1])
                fmax[ph] = max(fmax[ph], force[leg]["z"])
                prev = (p["x"], p["y"])
                travel = max(travel, math.hypot(p["x"] - at[0], p["y"] - at[1]))
            elif start is not None:
                off += 1
                if off >= BREAK_CYCLES:
                    end(n)
                    start = None
        if start is not None:
            end(max(truth))
    print(f"{dragged} dragged stances; path by phase:",
          ", ".join(f"{k} {v * 100:.0f} cm" for k, v in totals.most_common()))


if __name__ == "__main__":
    main()
