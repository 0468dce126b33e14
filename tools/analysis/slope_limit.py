#!/usr/bin/env python3
"""Which support feet sit at the friction limit on a sloped terrain, from a recording with truth.

  slope_limit.py FILE.mcap SLOPE_DEG UPHILL_DEG TAN_PHI COHESION_N

The limit is the terrain's: COHESION_N + TAN_PHI F_n (soil: c A, A the plate's area; 0 on hard
ground and foam, where TAN_PHI is mu), F_n along the plane's normal (SLOPE_DEG, rising towards
UPHILL_DEG). Counts, per planned phase and leg, the foot-cycles over 2 kN and those at 0.98 of
the limit or more (`hexmesh review`'s "at the friction limit"), the quantiles of F_t / limit per
phase, and the at-limit cycles per second of robot time.
"""
import collections
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tests"))
from mcap.reader import make_reader  # noqa: E402
from mcap_decode import Decoder  # noqa: E402

PHASES = {0: "swing", 1: "transition", 2: "support", 3: "hold", 4: "stand"}
LOADED_N = 2000.0
AT_LIMIT = 0.98


def main():
    path = sys.argv[1]
    slope, up = math.radians(float(sys.argv[2])), math.radians(float(sys.argv[3]))
    tan_phi, cohesion = float(sys.argv[4]), float(sys.argv[5])
    n = (-math.sin(slope) * math.cos(up), -math.sin(slope) * math.sin(up), math.cos(slope))
    decode = Decoder()
    topics = ["/hexmesh/plant/truth"] + [f"/hexmesh/ctrl/leg/{l}/command" for l in range(6)]
    truth, phase = {}, {}
    with open(path, "rb") as f:
        for schema, ch, m in make_reader(f).iter_messages(topics=topics):
            d = decode(schema, ch, m)
            seq = d["header"]["seq"]
            if ch.topic.endswith("truth"):
                truth[seq] = d["foot_force"]
            else:
                phase[(d["leg"], seq)] = d["phase"]
    loaded, at = collections.Counter(), collections.Counter()
    per_second = collections.Counter()
    ratios = collections.defaultdict(list)
    for seq, forces in truth.items():
        for leg in range(6):
            ph = phase.get((leg, seq))
            if ph is None or ph in (0, 3):
                continue
            f = forces[leg]
            f = (f["x"], f["y"], f["z"])
            f_n = sum(a * b for a, b in zip(f, n))
            if f_n <= LOADED_N:
                continue
            f_t = math.sqrt(max(0.0, sum(a * a for a in f) - f_n * f_n))
            limit = cohesion + tan_phi * f_n
            key = (PHASES[ph], leg)
            loaded[key] += 1
            ratios[PHASES[ph]].append(f_t / limit)
            if f_t >= AT_LIMIT * limit:
                at[key] += 1
                per_second[seq // 1000] += 1
    print("phase leg loaded at_limit share")
    for key in sorted(loaded):
        print(f"{key[0]} {key[1]} {loaded[key]} {at[key]} {100 * at[key] / loaded[key]:.1f} %")
    for ph, r in sorted(ratios.items()):
        r.sort()
        q = [r[int(x * (len(r) - 1))] for x in (0.1, 0.5, 0.9)]
        print(f"{ph}: F_t / limit p10 {q[0]:.2f} p50 {q[1]:.2f} p90 {q[2]:.2f}")
    print("at the limit per second:", " ".join(f"{s}:{c}" for s, c in sorted(per_second.items())))


if __name__ == "__main__":
    main()
