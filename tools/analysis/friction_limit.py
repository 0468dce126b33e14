#!/usr/bin/env python3
"""Where support feet sit at the friction limit, from a recording with ground truth.

  friction_limit.py FILE.mcap MU

Counts the foot-cycles of `hexmesh review`'s "at the friction limit" (a foot in a planned
support phase carrying more than 2 kN with a horizontal force of 0.98 MU or more of its
vertical one; flat ground, MU of the terrain file) by planned phase and leg, and by time in
that phase (250 ms bins), with the planned over the true vertical force; and, per leg, the
median horizontal over vertical force of feet carrying more than 3 kN after cycle 9000 (the
walk), every 50th cycle.
"""
import collections
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tests"))
from mcap.reader import make_reader  # noqa: E402
from mcap_decode import Decoder  # noqa: E402

PHASES = {0: "swing", 1: "transition", 2: "support", 3: "hold", 4: "stand"}


def main():
    path, mu = sys.argv[1], float(sys.argv[2])
    decode = Decoder()
    topics = ["/hexmesh/plant/truth"] + [f"/hexmesh/plan/leg/{l}" for l in range(6)]
    truth, plan = {}, {}
    with open(path, "rb") as f:
        for schema, ch, m in make_reader(f).iter_messages(topics=topics):
            d = decode(schema, ch, m)
            n = d["header"]["seq"]
            if ch.topic.endswith("truth"):
                truth[n] = d
            else:
                plan[(d["leg"], n)] = d
    by_leg, by_time = collections.Counter(), collections.Counter()
    ratio = collections.defaultdict(list)
    walking = collections.defaultdict(list)
    prev, start = {}, {}
    for n in sorted(truth):
        for leg in range(6):
            p = plan.get((leg, n))
            if p is None:
                continue
            ph = p["phase"]
            if prev.get(leg) != ph:
                start[leg] = n
            prev[leg] = ph
            f = truth[n]["foot_force"][leg]
            if n >= 9000 and n % 50 == 0 and f["z"] > 3000:
                walking[leg].append(math.hypot(f["x"], f["y"]) / f["z"])
            if f["z"] <= 2000 or ph in (0, 3):
                continue
            if math.hypot(f["x"], f["y"]) >= 0.98 * mu * f["z"]:
                name = PHASES.get(ph, ph)
                by_leg[(name, leg)] += 1
                by_time[(name, (n - start[leg]) // 250 * 250)] += 1
                ratio[name].append(p["force_desired"] / f["z"])
    print("by phase and leg:", sorted(by_leg.items()))
    print("by ms in the phase:", sorted(by_time.items()))
    for name, v in sorted(ratio.items()):
        v.sort()
        print(f"{name}: planned / true vertical force p10 {v[len(v) // 10]:.2f}, "
              f"median {v[len(v) // 2]:.2f}, p90 {v[9 * len(v) // 10]:.2f}")
    print("walking, horizontal / vertical force per leg (median):",
          [round(sorted(v)[len(v) // 2], 3) for _, v in sorted(walking.items())])


if __name__ == "__main__":
    main()
