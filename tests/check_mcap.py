#!/usr/bin/env python3
"""Independent check of a hexmesh recording with the Python `mcap` package.

  check_mcap.py FILE                 validate; print a JSON report
  check_mcap.py --compare A B        exit 0 when the payloads match (host clock fields, the
                                     recorder's counters and the log lines aside)
  check_mcap.py --leg-gap FILE LEG   the longest run of cycles without a command from LEG, and
                                     how much sensor-io's held counter of LEG rose over it
  check_mcap.py --window FILE T0 T1  over host CLOCK_MONOTONIC [T0, T1] ns: plant cycles (truth
                                     samples published), sensor-io's held counters' rise per
                                     leg, the torso's least clearance and largest tilt

Validation: the summary section and its indexes are present and consistent; every channel has
a protobuf schema with protobuf messages (the mesh's samples and Foxglove's /tf, /scene, /log)
or a JSON Schema with JSON messages (the recorder's counters); every message decodes by its
schema and has the schema's top-level fields. Exit code 1 on any failure.
"""
import json
import sys

from mcap.reader import make_reader
from mcap_decode import Decoder

# host clock fields: the samples' publish and collect times, and the Foxglove stamps of /tf
# and /scene (the recording's start time plus robot time in lockstep, arrival time in realtime)
HOST_CLOCK_FIELDS = {"publish_time_ns", "collect_ns", "timestamp"}


def clock_paths(desc, depth=0):
    """Paths to the host clock fields in a protobuf descriptor: tuples of (field, repeated)."""
    out = []
    for f in desc.fields:
        rep = f.is_repeated if hasattr(f, "is_repeated") else f.label == f.LABEL_REPEATED
        if f.name in HOST_CLOCK_FIELDS:
            out.append(((f.name, rep),))
        elif f.message_type is not None and depth < 8:
            out += [((f.name, rep),) + p for p in clock_paths(f.message_type, depth + 1)]
    return out


def clear(msg, path):
    (name, rep), rest = path[0], path[1:]
    if not rest:
        msg.ClearField(name)
    elif rep:
        for x in getattr(msg, name):
            clear(x, rest)
    elif msg.HasField(name):
        clear(getattr(msg, name), rest)


def strip(v):
    if isinstance(v, dict):
        return {k: strip(x) for k, x in v.items() if k not in HOST_CLOCK_FIELDS}
    if isinstance(v, list):
        return [strip(x) for x in v]
    return v


def check(path):
    errors = []
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None:
            print(json.dumps({"ok": False, "errors": ["no summary section"]}))
            return 1
        if summary.statistics is None:
            errors.append("no statistics record")
        counts = {}
        required = {}
        decode = Decoder()
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            if schema is not None and schema.encoding == "jsonschema" and ch.message_encoding == "json":
                s = json.loads(schema.data)
                required[cid] = set(s.get("properties", {}).keys())
            elif schema is not None and schema.encoding == "protobuf" and ch.message_encoding == "protobuf":
                # decoded messages hold every field of the descriptor: nothing to require
                try:
                    decode.factory.decoder_for("protobuf", schema)
                except Exception as e:  # a schema the protobuf runtime cannot load
                    errors.append(f"channel {ch.topic}: bad protobuf schema: {e}")
                    continue
            else:
                errors.append(f"channel {ch.topic}: missing schema or mixed encodings")
                continue
            counts[ch.topic] = 0
        chunk_count = len(summary.chunk_indexes)
        n = 0
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            try:
                # a protobuf message parsed by its schema holds every field
                body = decode.parse(schema, channel, message)
            except Exception as e:
                errors.append(f"{channel.topic} seq {message.sequence}: {e}")
                continue
            missing = required.get(channel.id, set()) - set(body.keys()) if channel.id in required else set()
            if missing:
                errors.append(f"{channel.topic} seq {message.sequence}: missing {sorted(missing)}")
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            n += 1
        stats_total = summary.statistics.message_count if summary.statistics else -1
        if stats_total != n:
            errors.append(f"statistics say {stats_total} messages, read {n}")
        for cid, c in (summary.statistics.channel_message_counts.items() if summary.statistics else []):
            topic = summary.channels[cid].topic
            if counts.get(topic) != c:
                errors.append(f"{topic}: statistics {c}, read {counts.get(topic)}")
        metadata = {}
        for m in reader.iter_metadata():
            metadata[m.name] = sorted(m.metadata.keys())
        report = {
            "ok": not errors,
            "messages": n,
            "chunks": chunk_count,
            "compression": sorted({ci.compression for ci in summary.chunk_indexes}),
            "topics": counts,
            "metadata": metadata,
            "errors": errors[:20],
        }
        print(json.dumps(report, indent=1))
        return 0 if not errors else 1


def payloads(path):
    out = {}
    decode = Decoder()
    paths = {}
    with open(path, "rb") as f:
        for schema, channel, message in make_reader(f).iter_messages(log_time_order=False):
            # the recorder's own counters and the processes' log lines are host-side text
            if channel.topic in ("/hexmesh/recorder/stats", "/log"):
                continue
            body = decode.parse(schema, channel, message)
            if isinstance(body, dict):
                out.setdefault(channel.topic, []).append(json.dumps(strip(body), sort_keys=True))
                continue
            # protobuf: the host clock fields cleared, the rest compared as deterministic bytes
            if schema.id not in paths:
                paths[schema.id] = clock_paths(body.DESCRIPTOR)
            for p in paths[schema.id]:
                clear(body, p)
            out.setdefault(channel.topic, []).append(body.SerializeToString(deterministic=True))
    return out


def compare(a, b):
    pa, pb = payloads(a), payloads(b)
    if pa.keys() != pb.keys():
        print(f"topics differ: {sorted(pa.keys() ^ pb.keys())}")
        return 1
    for topic in sorted(pa):
        la, lb = pa[topic], pb[topic]
        if la != lb:
            first = next((i for i, (x, y) in enumerate(zip(la, lb)) if x != y), min(len(la), len(lb)))
            print(f"{topic}: {len(la)} vs {len(lb)} messages, first difference at message {first}")
            return 1
    print(json.dumps({"identical": True, "topics": {t: len(v) for t, v in pa.items()}}))
    return 0


def leg_gap(path, leg):
    commands, held = [], {}
    with open(path, "rb") as f:
        topics = [f"/hexmesh/ctrl/leg/{leg}/command", "/hexmesh/io/stats"]
        decode = Decoder()
        for schema, channel, message in make_reader(f).iter_messages(topics=topics, log_time_order=False):
            body = decode(schema, channel, message)
            seq = body["header"]["seq"]
            if channel.topic == "/hexmesh/io/stats":
                held[seq] = body["held"][leg]
            else:
                commands.append(seq)
    commands.sort()
    best = (0, 0, 0)
    for a, b in zip(commands, commands[1:]):
        if b - a - 1 > best[0]:
            best = (b - a - 1, a, b)
    missing, before, after = best
    rise = held.get(after, 0) - held.get(before, 0) if missing else 0
    print(json.dumps({"longest_gap": missing, "from": before, "to": after, "held_rise": rise}))
    return 0


def window(path, t0, t1):
    import math
    truth, stats, est = [], [], []
    with open(path, "rb") as f:
        topics = ["/hexmesh/plant/truth", "/hexmesh/io/stats", "/hexmesh/est/terrain"]
        decode = Decoder()
        for schema, channel, message in make_reader(f).iter_messages(topics=topics, log_time_order=False):
            body = decode(schema, channel, message)
            t = body["header"]["publish_time_ns"]
            if channel.topic == "/hexmesh/io/stats":
                stats.append((t, body["held"], body["collect_ns"]))
            elif channel.topic == "/hexmesh/est/terrain":
                if t0 <= t <= t1:
                    est.append(body)
            elif t0 <= t <= t1:
                truth.append(body)
    stats.sort(key=lambda x: x[0])
    before = [h for t, h, _ in stats if t < t0]
    inside = [h for t, h, _ in stats if t0 <= t <= t1]
    # state frame's arrival to its command frame, us (nearest rank)
    collect = sorted(c / 1e3 for t, _, c in stats if t0 <= t <= t1)
    rank = lambda q: collect[min(len(collect) - 1, max(0, math.ceil(q * len(collect)) - 1))] if collect else 0.0
    if not before or not inside:
        print(json.dumps({"error": "no io/stats around the window"}))
        return 1
    rise = [b - a for a, b in zip(before[-1], inside[-1])]
    tilt = max((math.degrees(math.acos(max(-1.0, min(1.0, math.cos(b["rpy"][0]) * math.cos(b["rpy"][1]))))) for b in truth), default=0.0)
    clearance = min((b["torso_clearance"] for b in truth), default=0.0)
    print(json.dumps({
        "wall_ms": (t1 - t0) / 1e6,
        "plant_cycles": len(truth),
        "io_cycles": len(inside),
        "collect_us": {"p50": rank(0.5), "p99": rank(0.99), "max": collect[-1] if collect else 0.0},
        "held_rise": rise,
        "min_clearance_m": clearance,
        "max_tilt_deg": tilt,
        "estimates": len(est),
        "estimates_without_margin": sum(1 for e in est if e["nesm_valid"] != 1),
        "min_contact_feet": min((bin(e["contact_mask"]).count("1") for e in est), default=0),
    }))
    return 0


if __name__ == "__main__":
    if len(sys.argv) == 5 and sys.argv[1] == "--window":
        sys.exit(window(sys.argv[2], int(sys.argv[3]), int(sys.argv[4])))
    if len(sys.argv) == 4 and sys.argv[1] == "--leg-gap":
        sys.exit(leg_gap(sys.argv[2], int(sys.argv[3])))
    if len(sys.argv) == 4 and sys.argv[1] == "--compare":
        sys.exit(compare(sys.argv[2], sys.argv[3]))
    if len(sys.argv) == 2:
        sys.exit(check(sys.argv[1]))
    print(__doc__)
    sys.exit(2)
