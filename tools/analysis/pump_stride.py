#!/usr/bin/env python3
"""Mean pump pressure, flow and energy of the plant between two cycles of a recording.

  pump_stride.py FILE.mcap [FROM TO]   (default 16500 25500: the third stride of launch.toml)
"""
import json
import statistics
import sys

from mcap.reader import make_reader

sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2] / "tests"))
from mcap_decode import Decoder  # noqa: E402


def main():
    path = sys.argv[1]
    lo, hi = (int(sys.argv[2]), int(sys.argv[3])) if len(sys.argv) > 3 else (16500, 25500)
    p, q, e = [], [], []
    with open(path, "rb") as f:
        decode = Decoder()
        for schema, channel, m in make_reader(f).iter_messages(topics=["/hexmesh/plant/truth"]):
            d = decode(schema, channel, m)
            if lo <= d["header"]["seq"] < hi:
                p.append(d["supply_pressure"])
                q.append(d["pump_flow"])
                e.append(d["energy"])
    print(json.dumps({
        "mean_pressure_mpa": statistics.mean(p) / 1e6,
        "mean_flow_l_s": statistics.mean(q) * 1e3,
        "energy_kj": (e[-1] - e[0]) / 1e3,
    }))


if __name__ == "__main__":
    main()
