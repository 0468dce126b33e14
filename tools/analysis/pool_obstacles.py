#!/usr/bin/env python3
"""Pools the gait cycles of several `hexmesh experiment obstacles` runs (one per seed) and
prints, per method and ground (stones or step / level), the median of every score with its
95 % bootstrap interval (2000 resamples of the cycles, a fixed seed), then the ratios of the
methods' medians on stones or step, both sides resampled.

    for s in 1 2 3; do hexmesh experiment obstacles --in-process --seed $s --out obs-$s; done
    python3 tools/analysis/pool_obstacles.py obs-1/obstacles.json obs-2/obstacles.json obs-3/obstacles.json
"""
import json
import random
import sys

KEYS = ["max_roll_deg", "max_pitch_deg", "roll_excursion_deg", "pitch_excursion_deg", "force_err_rms_n"]
PAIRS = [("ic", "position-open"), ("af", "position-open"), ("ic", "position"), ("af", "position"), ("af", "ic")]


def median(v):
    """Nearest rank, the lower middle of an even count (as `hexmesh experiment`)."""
    v = sorted(v)
    return v[(len(v) - 1) // 2]


def main(files):
    rng = random.Random(0x5EED)
    runs = {}
    for f in files:
        for r in json.load(open(f)):
            runs.setdefault(r["method"], []).extend(r["each"])

    def boot(v):
        ms = sorted(median([rng.choice(v) for _ in v]) for _ in range(2000))
        return median(v), ms[50], ms[1949]

    def raised(m, k):
        return [x[k] for x in runs[m] if x["raised_landings"] > 0]

    for k in KEYS:
        print(f"\n{k}: median [95 % interval] (gait cycles)")
        for m, w in runs.items():
            for g, sel in (("stones or step", [x for x in w if x["raised_landings"] > 0]),
                           ("level", [x for x in w if x["raised_landings"] == 0])):
                v = [x[k] for x in sel]
                if not v:
                    continue
                a, lo, hi = boot(v)
                p = 0 if abs(a) >= 100 else 2
                print(f"  {m:<14} {g:<15} {a:.{p}f} [{lo:.{p}f}, {hi:.{p}f}] ({len(v)})")
    print("\nratios of medians on stones or step, 95 % interval")
    for k in ("roll_excursion_deg", "pitch_excursion_deg", "force_err_rms_n"):
        for a, b in PAIRS:
            if a not in runs or b not in runs:
                continue
            va, vb = raised(a, k), raised(b, k)
            rs = sorted(median([rng.choice(va) for _ in va]) / median([rng.choice(vb) for _ in vb])
                        for _ in range(2000))
            print(f"  {k:<20} {a}/{b}: {median(va) / median(vb):.2f} [{rs[50]:.2f}, {rs[1949]:.2f}]")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
