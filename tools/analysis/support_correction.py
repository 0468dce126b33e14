#!/usr/bin/env python3
"""The torso's height and the legs' force-loop corrections in support, from a recording.

  support_correction.py FILE.mcap [FROM_CYCLE [TO_CYCLE]]

Between the two cycles (default 20000-60000), prints the true torso height (mean, min, max)
and, per leg, the mean impedance correction `correction_z` of its command samples in support
(phase 2; positive pushes the foot down).
"""
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tests"))
from mcap.reader import make_reader  # noqa: E402
from mcap_decode import Decoder  # noqa: E402


def main():
    decode = Decoder()
    lo = int(sys.argv[2]) if len(sys.argv) > 2 else 20000
    hi = int(sys.argv[3]) if len(sys.argv) > 3 else 60000
    z, corr = [], {leg: [] for leg in range(6)}
    topics = ["/hexmesh/plant/truth"] + [f"/hexmesh/ctrl/leg/{leg}/command" for leg in range(6)]
    with open(sys.argv[1], "rb") as fh:
        for schema, ch, m in make_reader(fh).iter_messages(topics=topics):
            d = decode(schema, ch, m)
            if not lo <= d["header"]["seq"] <= hi:
                continue
            if ch.topic.endswith("truth"):
                z.append(d["position"][2])
            elif d["phase"] == 2:
                corr[d["leg"]].append(d["correction_z"])
    if not z:
        sys.exit(f"{sys.argv[1]}: no ground truth between cycles {lo} and {hi}")
    print(f"torso height {sum(z) / len(z):.3f} m (min {min(z):.3f}, max {max(z):.3f})")
    means = [f"{sum(v) / len(v):.3f}" if v else "-" for v in corr.values()]
    print("support correction_z by leg, m:", " ".join(means))


if __name__ == "__main__":
    main()
