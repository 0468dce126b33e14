#!/usr/bin/env python3
"""The force loops' common mode, from a recording: what the six loops cannot change.

  common_mode.py FILE.mcap [FROM_CYCLE [TO_CYCLE]]

Per cycle over the legs under force control (transition, support, stand), from the leg
commands: the sum of the force errors F_r - F (the part of the errors equilibrium forbids the
loops to remove) and the mean correction; corrections at the clamp; the true torso height; and
the torso's height against its plan as the robot measures it: minus the mean over the support
feet in contact of each foot's measured height in the torso frame (the estimator's foot
positions, turned by the IMU's attitude) above its plan. Prints medians and ranges between the
two cycles (default 10000 to the end).
"""
import math
import os
import statistics
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tests"))
from mcap.reader import make_reader  # noqa: E402
from mcap_decode import Decoder  # noqa: E402

DOWN = (1, 2, 4)
CLAMP_M = 0.15  # [leg_ctrl] max_correction of the shipped launch files


def xyz(v):
    return (v["x"], v["y"], v["z"])


def torso_z(rpy):
    """The torso's z axis in frame B (the third column of R = Rz Ry Rx): p_torso.z = it . p_b."""
    r, p, y = rpy
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    return (cy * sp * cr + sy * sr, sy * sp * cr - cy * sr, cp * cr)


def main():
    decode = Decoder()
    lo = int(sys.argv[2]) if len(sys.argv) > 2 else 10000
    hi = int(sys.argv[3]) if len(sys.argv) > 3 else 1 << 62
    cyc = {}
    height = {}
    rpy, feet, plan = {}, {}, {}
    topics = ["/hexmesh/plant/truth", "/hexmesh/robot/state", "/hexmesh/est/terrain"]
    topics += [f"/hexmesh/ctrl/leg/{leg}/command" for leg in range(6)]
    topics += [f"/hexmesh/plan/leg/{leg}" for leg in range(6)]
    with open(sys.argv[1], "rb") as fh:
        for schema, ch, m in make_reader(fh).iter_messages(topics=topics):
            d = decode(schema, ch, m)
            seq = d["header"]["seq"]
            if not lo <= seq <= hi:
                continue
            if ch.topic.endswith("truth"):
                height[seq] = d["position"][2]
            elif ch.topic.endswith("state"):
                rpy[seq] = d["imu"]["rpy"]
            elif ch.topic.endswith("terrain"):
                feet[seq] = (d["foot_b"], d["contact_mask"])
            elif "/plan/" in ch.topic:
                if d["phase"] in (2, 4):
                    plan.setdefault(seq, {})[d["leg"]] = d["foot_pos"][2]
            elif d.get("phase", 0) in DOWN:
                c = cyc.setdefault(seq, [0.0, 0.0, 0, 0])
                c[0] += d.get("force_desired", 0.0) - d.get("force_measured", 0.0)
                c[1] += d.get("correction_z", 0.0)
                c[2] += 1
                c[3] += abs(d.get("correction_z", 0.0)) >= CLAMP_M - 1e-9
    if not cyc:
        sys.exit(f"{sys.argv[1]}: no leg commands under force control in cycles {lo}-{hi}")
    err = [c[0] for c in cyc.values()]
    mean_c = [c[1] / c[2] for c in cyc.values()]
    clamped = sum(c[3] for c in cyc.values())
    q = lambda v: statistics.quantiles(v, n=20)  # noqa: E731
    print(f"cycles {min(cyc)}-{max(cyc)}: {len(cyc)}")
    print(f"sum of force errors, N: median {statistics.median(err):.0f}, 5-95 % {q(err)[0]:.0f} .. {q(err)[-1]:.0f}")
    print(f"mean correction, m: median {statistics.median(mean_c):.4f}, 5-95 % {q(mean_c)[0]:.4f} .. {q(mean_c)[-1]:.4f}, max {max(mean_c):.4f}")
    h = list(height.values())
    print(f"torso height (truth), m: median {statistics.median(h):.4f}, min {min(h):.4f}, max {max(h):.4f}")
    above = []
    for seq, legs in plan.items():
        if seq not in rpy or seq not in feet:
            continue
        foot_b, mask = feet[seq]
        r = torso_z(rpy[seq])
        d = [sum(a * b for a, b in zip(r, xyz(foot_b[leg]))) - z
             for leg, z in legs.items() if mask >> leg & 1]
        if len(d) >= 3:
            above.append(-sum(d) / len(d))
    if above:
        print(f"torso height against plan (feet), m: median {statistics.median(above):.4f}, 5-95 % {q(above)[0]:.4f} .. {q(above)[-1]:.4f}, max |.| {max(map(abs, above)):.4f} ({len(above)} cycles)")
    print(f"leg-cycles at the clamp ({CLAMP_M} m): {clamped}")


if __name__ == "__main__":
    main()
