#!/usr/bin/env python3
"""Validates an rsm-hil MCAP recording with independent readers.

Uses the reference `mcap` reader (with CRC checks) and the `mcap-ros2-support` CDR decoder.
For every channel it checks that the schema is `ros2msg` and the encoding `cdr`, that every
message decodes, that the decoded fields re-encode (little-endian, 8-byte words) to exactly
the message body after the CDR header `00 01 00 00` (so the body is the `#[repr(C)]`
layout), that `seq` has no gaps, that the MCAP sequence is `seq` mod 2^32, and that the
summary's counts match. Optionally it checks the message count of every channel and the
`config.toml` attachment.

Usage: validate_mcap.py FILE [--expect-count N] [--expect-config]
Prints a JSON report on stdout; exits 1 (with the problems on stderr) if any check fails.
Run it with the virtual environment of scripts/setup-python.sh: .venv/bin/python.
"""

import argparse
import json
import struct
import sys

from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

CDR_LE_HEADER = b"\x00\x01\x00\x00"
EXPECTED_TOPICS = [
    "/measurement",
    "/actuation",
    "/setpoint",
    "/controller_state",
    "/plant_truth",
    "/cycle_timing",
]


def flatten(message):
    """The decoded fields in schema order, arrays expanded."""
    values = []
    for name in message.__slots__:
        value = getattr(message, name)
        if isinstance(value, (list, tuple)):
            values.extend(value)
        else:
            values.append(value)
    return values


def reencode(values):
    """Little-endian 8-byte words: uint64 for ints, float64 for floats."""
    fmt = "<" + "".join("Q" if isinstance(v, int) else "d" for v in values)
    return struct.pack(fmt, *values)


def validate(path, expect_count, expect_config):
    errors = []
    channels = {}
    with open(path, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
        if summary is None:
            errors.append("the file has no summary section")
        for schema, channel, message, decoded in reader.iter_decoded_messages(log_time_order=False):
            topic = channel.topic
            info = channels.setdefault(
                topic,
                {
                    "type_name": channel.metadata.get("type_name"),
                    "schema": schema.name,
                    "count": 0,
                    "first_seq": None,
                    "last_seq": None,
                    "gaps": 0,
                    "bad_bodies": 0,
                    "bad_sequence_numbers": 0,
                },
            )
            if info["count"] == 0:
                if schema.encoding != "ros2msg" or channel.message_encoding != "cdr":
                    errors.append(f"{topic}: schema {schema.encoding}, encoding {channel.message_encoding}")
            data = message.data
            if not data.startswith(CDR_LE_HEADER) or reencode(flatten(decoded)) != data[4:]:
                info["bad_bodies"] += 1
            seq = decoded.seq
            if info["last_seq"] is not None and seq != info["last_seq"] + 1:
                info["gaps"] += 1
            if message.sequence != seq % (1 << 32):
                info["bad_sequence_numbers"] += 1
            if info["first_seq"] is None:
                info["first_seq"] = seq
            info["last_seq"] = seq
            info["count"] += 1
        if summary is not None:
            counts = summary.statistics.channel_message_counts if summary.statistics else {}
            for channel_id, channel in summary.channels.items():
                read = channels.get(channel.topic, {}).get("count", 0)
                if counts.get(channel_id, 0) != read:
                    errors.append(f"{channel.topic}: summary counts {counts.get(channel_id, 0)}, read {read}")
        config = [a for a in reader.iter_attachments() if a.name == "config.toml"]
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}

    for topic, info in channels.items():
        for key in ("gaps", "bad_bodies", "bad_sequence_numbers"):
            if info[key]:
                errors.append(f"{topic}: {info[key]} {key.replace('_', ' ')}")
    if expect_count is not None:
        for topic in EXPECTED_TOPICS:
            count = channels.get(topic, {}).get("count", 0)
            if count != expect_count:
                errors.append(f"{topic}: {count} messages, expected {expect_count}")
    if expect_config and len(config) != 1:
        errors.append(f"expected one config.toml attachment, found {len(config)}")
    report = {
        "file": path,
        "channels": channels,
        "config_toml": config[0].data.decode() if config else None,
        "metadata": metadata,
        "errors": errors,
    }
    return report


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("file")
    parser.add_argument("--expect-count", type=int, help="messages every stream must hold")
    parser.add_argument("--expect-config", action="store_true", help="require config.toml")
    args = parser.parse_args()
    try:
        report = validate(args.file, args.expect_count, args.expect_config)
    except Exception as error:  # any reader or decoder failure is a failed validation
        print(f"{args.file}: {type(error).__name__}: {error}", file=sys.stderr)
        return 1
    print(json.dumps(report, indent=2))
    for problem in report["errors"]:
        print(f"{args.file}: {problem}", file=sys.stderr)
    return 1 if report["errors"] else 0


if __name__ == "__main__":
    sys.exit(main())
