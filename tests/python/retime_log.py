#!/usr/bin/env python3
"""Rewrite a magsim log the way a robot's recorder writes its bag, with the
`mcap` package (software magsim did not write), for tests/closed_loop/input.rs.

Each magnetometer i is stamped i x SKEW later than sensor 0 (sensors read in
sequence on one bus) plus a small jitter; every reading and odometry message is
logged at its stamp plus a delivery latency drawn from [0, LATENCY]; a fraction
DROP of them is dropped. The payloads are copied byte for byte except the header
stamp (the first field of MagneticField and Odometry in CDR). Everything else
(truth, tf, metadata, attachments) is copied as it was. Messages are written in
log-time order, as a recorder receives them.

Prints JSON: {"dropped_readings": N, "dropped_odometry": M, "messages": K}.

    retime_log.py IN.mcap OUT.mcap [--latency-ms 3] [--skew-ms 0.5]
                  [--jitter-ms 0.05] [--drop 0.01] [--seed 1]
"""

import argparse
import json
import random
import re
import struct
import sys

from mcap.reader import make_reader
from mcap.writer import Writer

MAG = re.compile(r"^/mag/(\d+)$")


def stamp_of(data: bytes):
    """The header stamp (sec, nanosec) and the byte order of a CDR payload."""
    order = "<" if data[1] == 1 else ">"
    sec, nsec = struct.unpack_from(order + "iI", data, 4)
    return sec * 1_000_000_000 + nsec, order


def with_stamp(data: bytes, t_ns: int, order: str) -> bytes:
    out = bytearray(data)
    struct.pack_into(order + "iI", out, 4, t_ns // 1_000_000_000, t_ns % 1_000_000_000)
    return bytes(out)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("input")
    ap.add_argument("output")
    ap.add_argument("--latency-ms", type=float, default=3.0)
    ap.add_argument("--skew-ms", type=float, default=0.5)
    ap.add_argument("--jitter-ms", type=float, default=0.05)
    ap.add_argument("--drop", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=1)
    a = ap.parse_args()
    rng = random.Random(a.seed)
    ms = 1_000_000

    with open(a.input, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        metadata = [(m.name, dict(m.metadata)) for m in reader.iter_metadata()]
        attachments = [
            (x.name, x.log_time, x.create_time, x.media_type, x.data)
            for x in reader.iter_attachments()
        ]
        out_messages = []
        dropped = {"dropped_readings": 0, "dropped_odometry": 0}
        for schema, channel, message in reader.iter_messages(log_time_order=True):
            data, log_time = message.data, message.log_time
            m = MAG.match(channel.topic)
            if m or channel.topic == "/odom":
                if rng.random() < a.drop:
                    key = "dropped_readings" if m else "dropped_odometry"
                    dropped[key] += 1
                    continue
                stamp, order = stamp_of(data)
                if m:
                    jitter = rng.uniform(-a.jitter_ms, a.jitter_ms)
                    stamp += round((int(m.group(1)) * a.skew_ms + jitter) * ms)
                    data = with_stamp(data, stamp, order)
                log_time = stamp + round(rng.uniform(0.0, a.latency_ms) * ms)
            out_messages.append((log_time, channel.id, message.sequence, data))

    out_messages.sort(key=lambda m: m[0])
    with open(a.output, "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="tests/python/retime_log.py")
        schema_ids = {
            sid: w.register_schema(name=s.name, encoding=s.encoding, data=s.data)
            for sid, s in summary.schemas.items()
        }
        channel_ids = {
            cid: w.register_channel(
                topic=c.topic,
                message_encoding=c.message_encoding,
                schema_id=schema_ids[c.schema_id],
                metadata=dict(c.metadata),
            )
            for cid, c in summary.channels.items()
        }
        for log_time, cid, seq, data in out_messages:
            w.add_message(
                channel_id=channel_ids[cid],
                log_time=log_time,
                publish_time=log_time,
                sequence=seq,
                data=data,
            )
        for name, meta in metadata:
            w.add_metadata(name, meta)
        for name, log_time, create_time, media_type, data in attachments:
            w.add_attachment(
                create_time=create_time,
                log_time=log_time,
                name=name,
                media_type=media_type,
                data=data,
            )
        w.finish()
    print(json.dumps({**dropped, "messages": len(out_messages)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
