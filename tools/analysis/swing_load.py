#!/usr/bin/env python3
"""Where in the swing the feet carry load, from a recording with ground truth.

  swing_load.py FILE.mcap

Per leg, the swing foot-cycles (the leg command's phase) whose true foot force is over 2 kN,
binned by 100 ms from the swing's start: [(ms, foot-cycles), ...].
"""
import collections
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tests"))
from mcap.reader import make_reader  # noqa: E402
from mcap_decode import Decoder  # noqa: E402

SWING = 0


def main():
    phase, truth = {}, {}
    decode = Decoder()
    topics = ["/hexmesh/plant/truth"] + [f"/hexmesh/ctrl/leg/{l}/command" for l in range(6)]
    with open(sys.argv[1], "rb") as f:
        for schema, ch, m in make_reader(f).iter_messages(topics=topics):
            d = decode(schema, ch, m)
            n = d["header"]["seq"]
            if ch.topic.endswith("truth"):
                truth[n] = d
            else:
                phase[(d["leg"], n)] = d["phase"]
    for leg in range(6):
        bins, prev, start = collections.Counter(), None, None
        for n in sorted(truth):
            ph = phase.get((leg, n))
            if ph == SWING and prev != SWING:
                start = n
            prev = ph
            if ph == SWING and truth[n]["foot_force"][leg]["z"] > 2000:
                bins[(n - start) // 100 * 100] += 1
        print(leg, sorted(bins.items()))


if __name__ == "__main__":
    main()
