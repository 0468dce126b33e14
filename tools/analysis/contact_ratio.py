#!/usr/bin/env python3
"""The legs' horizontal foot forces per unit vertical force, from the robot's own sensors.

  contact_ratio.py FILE.mcap [FROM TO]   (default 16500 25500: the third stride of launch.toml)

Reads /hexmesh/robot/state (foot force sensors in the torso frame, IMU roll and pitch), turns
each support foot's force into the torso's heading frame (x forward, y left, z up) and prints,
per leg, sum(f_x) / sum(f_z) and sum(f_y) / sum(f_z) over the samples where the foot carries
more than a quarter of its share of the weight. The last line is the `contact_ratio` entry of
`[planner.posture]`: the inward part, averaged over the front and rear legs along the torso and
over all legs across it (legs LF LM LR RF RM RR, as robot.toml).
"""
import json
import math
import sys

from mcap.reader import make_reader

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2] / "tests"))
from mcap_decode import Decoder  # noqa: E402

LEGS = 6


def heading_frame(f, roll, pitch):
    """R_y(pitch) R_x(roll) f: the torso frame without its yaw (eq. 2)."""
    x, y, z = f
    cr, sr, cp, sp = math.cos(roll), math.sin(roll), math.cos(pitch), math.sin(pitch)
    y, z = cr * y - sr * z, sr * y + cr * z
    x, z = cp * x + sp * z, -sp * x + cp * z
    return x, y, z


def main():
    path = sys.argv[1]
    lo, hi = (int(sys.argv[2]), int(sys.argv[3])) if len(sys.argv) > 3 else (16500, 25500)
    sums = [[0.0, 0.0, 0.0] for _ in range(LEGS)]
    count = [0] * LEGS
    with open(path, "rb") as f:
        decode = Decoder()
        for schema, channel, m in make_reader(f).iter_messages(topics=["/hexmesh/robot/state"]):
            d = decode(schema, channel, m)
            if not lo <= d["header"]["seq"] < hi:
                continue
            roll, pitch = d["imu"]["rpy"][0], d["imu"]["rpy"][1]
            feet = [heading_frame(leg["foot_force_xyz"], roll, pitch) for leg in d["legs"]]
            total = sum(max(v[2], 0.0) for v in feet)
            for l, v in enumerate(feet):
                if v[2] > 0.25 * total / LEGS:
                    for k in range(3):
                        sums[l][k] += v[k]
                    count[l] += 1
    if not all(count):
        sys.exit(f"{path}: a leg carried no load between cycles {lo} and {hi}: {count}")
    ratios = [[s[0] / s[2], s[1] / s[2]] for s in sums]
    for l, (r, n) in enumerate(zip(ratios, count)):
        print(f"leg {l}: forward {r[0]:+.3f} left {r[1]:+.3f} over {n} samples")
    # inward: front legs pushed back, rear legs forward, left legs right, right legs left
    along = [-ratios[l][0] * s for l, s in ((0, 1), (3, 1), (2, -1), (5, -1))]
    across = [-ratios[l][1] * (1 if l < 3 else -1) for l in range(LEGS)]
    print(f"contact_ratio = [{sum(along) / 4:.3f}, {sum(across) / LEGS:.3f}]")


if __name__ == "__main__":
    main()
