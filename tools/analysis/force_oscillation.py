#!/usr/bin/env python3
"""How a leg's support force oscillates, from a recording of its command samples.

  force_oscillation.py FILE.mcap LEG

For each support phase (phase 2) of at least 2 s of leg LEG (0 LF .. 5 RR), prints the
strongest frequency of the force error F - F_r between 0.3 and 20 Hz (a Hann-windowed DFT on
a 0.02 Hz grid), then the error's standard deviation over every support cycle.
"""
import cmath
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "..", "tests"))
from mcap.reader import make_reader  # noqa: E402
from mcap_decode import Decoder  # noqa: E402

DT = 1e-3


def peak_hz(x):
    n = len(x)
    mean = sum(x) / n
    w = [(v - mean) * (0.5 - 0.5 * math.cos(2 * math.pi * i / (n - 1))) for i, v in enumerate(x)]
    best, at = -1.0, 0.0
    f = 0.3
    while f < 20.0:
        step = cmath.exp(-2j * math.pi * f * DT)
        z, acc = 1.0 + 0j, 0j
        for v in w:
            acc += v * z
            z *= step
        if abs(acc) > best:
            best, at = abs(acc), f
        f += 0.02
    return at


def main():
    decode = Decoder()
    leg = int(sys.argv[2])
    err, phase = [], []
    with open(sys.argv[1], "rb") as fh:
        topic = f"/hexmesh/ctrl/leg/{leg}/command"
        for schema, ch, m in make_reader(fh).iter_messages(topics=[topic]):
            d = decode(schema, ch, m)
            err.append(d["force_measured"] - d["force_desired"])
            phase.append(d["phase"])
    runs, start = [], None
    for i, p in enumerate(phase + [None]):
        if p == 2 and start is None:
            start = i
        elif p != 2 and start is not None:
            runs.append((start, i))
            start = None
    support = [v for a, b in runs for v in err[a:b]]
    for a, b in runs:
        if b - a >= 2000:
            print(f"support cycles {a}-{b}: strongest line {peak_hz(err[a:b]):.2f} Hz")
    if support:
        mean = sum(support) / len(support)
        std = math.sqrt(sum((v - mean) ** 2 for v in support) / len(support))
        print(f"{len(runs)} support phases, force error std {std:.0f} N")


if __name__ == "__main__":
    main()
