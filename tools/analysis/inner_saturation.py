#!/usr/bin/env python3
"""Per 30 s of a recording: the leg-cycles with a foot force above 30 kN, and with the learning
inner loop's network output near its bound (|u_n| above 45 mrad on any joint, u_max 50 mrad).

  inner_saturation.py RECORDING.mcap
"""
import json
import sys
from collections import Counter

from mcap.reader import make_reader

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2] / "tests"))
from mcap_decode import Decoder  # noqa: E402


def main(path):
    force, near = Counter(), Counter()
    decode = Decoder()
    topics = [f"/hexmesh/ctrl/leg/{i}/command" for i in range(6)]
    with open(path, "rb") as f:
        for schema, channel, m in make_reader(f).iter_messages(topics=topics):
            b = decode(schema, channel, m)
            t = b["header"]["seq"] // 30000 * 30
            force[t] += b["force_measured"] > 30000
            near[t] += max(abs(x) for x in b["u_nn"]) > 0.045
    print(json.dumps({"from_s": sorted(force), "force_above_30kN": [force[t] for t in sorted(force)],
                      "u_n_above_45mrad": [near[t] for t in sorted(force)]}))


if __name__ == "__main__":
    if len(sys.argv) != 2:
        print(__doc__)
        sys.exit(2)
    main(sys.argv[1])
