#!/usr/bin/env python3
"""A Foxglove WebSocket client for the live-view tests (tests/live_view.rs).

Speaks the protocol the foxglove 0.30 server serves (subprotocol `foxglove.sdk.v1`): JSON
`serverInfo` and `advertise`, a `subscribe` to every advertised channel, binary message data
(opcode 0x01, u32 subscription id, u64 log time, payload; little-endian).

Modes (each prints one JSON object on stdout):
  collect URL OUT      subscribe to every channel, keep every message until the server closes
                       the connection, write them to OUT (JSON)
  read URL             subscribe to every channel, read and count every message until the
                       server closes the connection (the benchmark's reading client)
  lean URL             as `read`, with RFC 6455 spoken by hand on a plain socket: a reader
                       that costs a few per cent of a CPU at full rate (the `websockets`
                       client costs about 30 %), standing for a viewer on another machine
  stall URL READY      subscribe to every channel, touch READY, then never read again
  refused URL PROTO    connect offering only the subprotocol PROTO; report the server's answer
  compare OUT MCAP     decode every collected message with mcap_ros2's decoder (the one that
                       validates recordings, scripts/validate_mcap.py) and compare its bytes
                       with the recorded message of the same channel and sequence number
Run it with the virtual environment of scripts/setup-python.sh (websockets, mcap,
mcap-ros2-support).
"""

import json
import os
import struct
import sys
import time

SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 0x01
OP_TIME = 0x02
CHANNELS = 6


def connect(url, subprotocol, timeout_s):
    """Connects, retrying until the server listens (the test starts the client first)."""
    from websockets.sync.client import connect as ws_connect

    # The test starts the run once the client is this far (Python and its imports are slow).
    print("connecting", flush=True)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            return ws_connect(url, subprotocols=[subprotocol], max_size=None, open_timeout=5)
        except (ConnectionRefusedError, OSError):
            if time.monotonic() > deadline:
                raise
            time.sleep(0.005)


def subscribe_all(ws, stage_s=None):
    """Reads serverInfo and advertisements until every channel is known; subscribes (with
    `stage_s`: to the first channel, then to the others `stage_s` later, as a layout whose
    user scripts subscribe after its plots)."""
    channels = {}
    server_info = None
    while len(channels) < CHANNELS:
        msg = ws.recv(timeout=30)
        if isinstance(msg, bytes):
            continue
        obj = json.loads(msg)
        if obj.get("op") == "serverInfo":
            server_info = obj
        elif obj.get("op") == "advertise":
            for ch in obj["channels"]:
                channels[ch["id"]] = ch
    subs = [{"id": i + 1, "channelId": cid} for i, cid in enumerate(sorted(channels))]
    if stage_s is None:
        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
    else:
        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs[:1]}))
        time.sleep(float(stage_s))
        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs[1:]}))
    by_sub = {s["id"]: channels[s["channelId"]] for s in subs}
    return server_info, channels, by_sub


def collect(url, out):
    ws = connect(url, SUBPROTOCOL, 120)
    server_info, channels, by_sub = subscribe_all(ws)
    raw = []
    try:
        while True:
            msg = ws.recv()
            if isinstance(msg, bytes):
                raw.append(msg)
    except Exception:  # the server closed the connection at the end of the run
        pass
    messages = {}
    bad_frames = 0
    times = []
    for frame in raw:
        if len(frame) == 9 and frame[0] == OP_TIME:
            times.append(struct.unpack_from("<Q", frame, 1)[0])
            continue
        if len(frame) < 13 or frame[0] != OP_MESSAGE_DATA:
            bad_frames += 1
            continue
        sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
        ch = by_sub.get(sub_id)
        if ch is None:
            bad_frames += 1
            continue
        messages.setdefault(ch["topic"], []).append([log_time, frame[13:].hex()])
    with open(out, "w") as f:
        json.dump(
            {
                "subprotocol": ws.subprotocol,
                "server_name": (server_info or {}).get("name"),
                "capabilities": (server_info or {}).get("capabilities"),
                "channels": list(channels.values()),
                "messages": messages,
                "times": times,
                "bad_frames": bad_frames,
            },
            f,
        )
    print(json.dumps({"frames": len(raw), "bad_frames": bad_frames}))


def read(url, stage_s=None):
    ws = connect(url, SUBPROTOCOL, 120)
    _, _, by_sub = subscribe_all(ws, stage_s)
    frames = 0
    per_topic = {}
    try:
        while True:
            msg = ws.recv()
            if isinstance(msg, bytes) and msg[:1] == bytes([OP_MESSAGE_DATA]):
                frames += 1
                ch = by_sub.get(struct.unpack_from("<I", msg, 1)[0])
                if ch is not None:
                    seq = struct.unpack_from("<Q", msg, 13 + 4)[0] if len(msg) >= 25 else None
                    t = per_topic.setdefault(ch["topic"], {"frames": 0, "min_seq": seq})
                    t["frames"] += 1
                    if seq is not None and (t["min_seq"] is None or seq < t["min_seq"]):
                        t["min_seq"] = seq
    except Exception:  # the server closed the connection at the end of the run
        pass
    print(json.dumps({"frames": frames, "per_topic": per_topic}))


def lean_connect(url, subprotocol, timeout_s):
    """Opens the WebSocket by hand (RFC 6455 handshake, offering `subprotocol`); returns the
    socket and the bytes that came after the server's handshake."""
    import base64
    import socket

    host, port = url.removeprefix("ws://").rstrip("/").rsplit(":", 1)
    print("connecting", flush=True)
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            sock = socket.create_connection((host, int(port)), timeout=5)
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.005)
    key = base64.b64encode(os.urandom(16)).decode()
    sock.sendall(
        (
            f"GET / HTTP/1.1\r\nHost: {host}:{port}\r\nUpgrade: websocket\r\n"
            f"Connection: Upgrade\r\nSec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
            f"Sec-WebSocket-Protocol: {subprotocol}\r\n\r\n"
        ).encode()
    )
    buf = b""
    while b"\r\n\r\n" not in buf:
        data = sock.recv(4096)
        if not data:
            raise ConnectionError(f"{url}: connection closed during the handshake")
        buf += data
    head, rest = buf.split(b"\r\n\r\n", 1)
    status = head.split(b"\r\n", 1)[0].decode("latin-1")
    if " 101 " not in status:
        raise ConnectionError(f"{url}: handshake refused: {status}")
    sock.settimeout(None)
    return sock, bytearray(rest)


def lean_send(sock, opcode, data):
    """Sends one masked client frame (RFC 6455 5.3)."""
    mask = os.urandom(4)
    n = len(data)
    if n < 126:
        head = bytes([0x80 | opcode, 0x80 | n])
    elif n < 65536:
        head = bytes([0x80 | opcode, 0x80 | 126]) + struct.pack(">H", n)
    else:
        head = bytes([0x80 | opcode, 0x80 | 127]) + struct.pack(">Q", n)
    sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))


def lean_frames(sock, buf, keep):
    """Yields (opcode, payload) for every server frame until the server closes the
    connection; of a binary frame only its first `keep` bytes (the rest is read and
    dropped). Answers pings."""
    pos = 0
    while True:
        while len(buf) - pos >= 2:
            first, n = buf[pos], buf[pos + 1] & 0x7F
            head = 2
            if n == 126:
                head = 4
                if len(buf) - pos < head:
                    break
                n = struct.unpack_from(">H", buf, pos + 2)[0]
            elif n == 127:
                head = 10
                if len(buf) - pos < head:
                    break
                n = struct.unpack_from(">Q", buf, pos + 2)[0]
            if len(buf) - pos < head + n:
                break
            opcode = first & 0x0F
            if not first & 0x80 or opcode == 0:
                raise ValueError("fragmented frame: the server sends whole messages")
            end = pos + head + min(n, keep) if opcode == 0x2 else pos + head + n
            payload = bytes(buf[pos + head : end])
            pos += head + n
            if opcode == 0x9:
                lean_send(sock, 0xA, payload)
                continue
            yield opcode, payload
        del buf[:pos]
        pos = 0
        data = sock.recv(1 << 20)
        if not data:
            return
        buf += data


def lean(url):
    sock, buf = lean_connect(url, SUBPROTOCOL, 120)
    # Opcode, u32 subscription id, u64 log time, CDR header, u64 seq: 25 bytes.
    frames_in = lean_frames(sock, buf, 25)
    channels = {}
    for opcode, payload in frames_in:
        if opcode == 0x1:
            obj = json.loads(payload)
            if obj.get("op") == "advertise":
                for ch in obj["channels"]:
                    channels[ch["id"]] = ch
            if len(channels) >= CHANNELS:
                break
    subs = [{"id": i + 1, "channelId": cid} for i, cid in enumerate(sorted(channels))]
    lean_send(sock, 0x1, json.dumps({"op": "subscribe", "subscriptions": subs}).encode())
    by_sub = {s["id"]: channels[s["channelId"]]["topic"] for s in subs}
    frames = 0
    per_topic = {}
    for opcode, payload in frames_in:
        if opcode == 0x8:
            break
        if opcode != 0x2 or payload[:1] != bytes([OP_MESSAGE_DATA]) or len(payload) < 25:
            continue
        frames += 1
        sub_id = struct.unpack_from("<I", payload, 1)[0]
        seq = struct.unpack_from("<Q", payload, 17)[0]
        topic = by_sub.get(sub_id)
        if topic is None:
            continue
        t = per_topic.setdefault(topic, {"frames": 0, "min_seq": seq, "max_seq": seq})
        t["frames"] += 1
        t["min_seq"] = min(t["min_seq"], seq)
        t["max_seq"] = max(t["max_seq"], seq)
    print(json.dumps({"frames": frames, "per_topic": per_topic}))


def stall(url, ready):
    ws = connect(url, SUBPROTOCOL, 120)
    subscribe_all(ws)
    with open(ready, "w") as f:
        f.write(str(os.getpid()))
    # Never read again: the socket fills up and the server's queue for this client with it.
    while True:
        time.sleep(3600)


def refused(url, subprotocol):
    from websockets.exceptions import InvalidStatus

    try:
        ws = connect(url, subprotocol, 120)
    except InvalidStatus as e:
        body = e.response.body.decode("utf-8", "replace") if e.response.body else ""
        print(json.dumps({"refused": True, "status": e.response.status_code, "body": body}))
        return
    print(json.dumps({"refused": False, "subprotocol": ws.subprotocol}))
    ws.close()


def compare(capture, recording):
    sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "scripts"))
    from mcap.reader import make_reader
    from mcap.records import Schema
    from mcap_ros2.decoder import DecoderFactory
    from validate_mcap import CDR_LE_HEADER, flatten, reencode

    with open(capture) as f:
        cap = json.load(f)
    recorded = {}
    schemas = {}
    with open(recording, "rb") as stream:
        reader = make_reader(stream, validate_crcs=True)
        for schema, channel, message in reader.iter_messages():
            seq = struct.unpack_from("<Q", message.data, 4)[0]
            recorded.setdefault(channel.topic, {})[seq] = message.data
            schemas[channel.topic] = (
                schema.name,
                schema.encoding,
                schema.data.decode(),
                channel.message_encoding,
                channel.metadata.get("type_name"),
            )
    factory = DecoderFactory()
    report = {"subprotocol": cap["subprotocol"], "bad_frames": cap["bad_frames"], "topics": {}}
    for ch in cap["channels"]:
        topic = ch["topic"]
        live_schema = (
            ch["schemaName"],
            ch["schemaEncoding"],
            ch["schema"],
            ch["encoding"],
            (ch.get("metadata") or {}).get("type_name"),
        )
        # The factory caches a decoder per schema id: the channel id keeps them apart.
        schema = Schema(id=ch["id"], name=ch["schemaName"], encoding=ch["schemaEncoding"],
                        data=ch["schema"].encode())
        decode = factory.decoder_for(ch["encoding"], schema)
        t = {
            "schema_equal": live_schema == schemas.get(topic),
            "received": 0,
            "decoded": 0,
            "identical": 0,
            "different": 0,
            "not_recorded": 0,
            "recorded": len(recorded.get(topic, {})),
            "min_seq": None,
            "max_seq": None,
        }
        for _log_time, payload_hex in cap["messages"].get(topic, []):
            data = bytes.fromhex(payload_hex)
            t["received"] += 1
            try:
                msg = decode(data)
                if data[:4] == CDR_LE_HEADER and reencode(flatten(msg)) == data[4:]:
                    t["decoded"] += 1
            except Exception:
                pass
            seq = struct.unpack_from("<Q", data, 4)[0] if len(data) >= 12 else None
            t["min_seq"] = seq if t["min_seq"] is None else min(t["min_seq"], seq)
            t["max_seq"] = seq if t["max_seq"] is None else max(t["max_seq"], seq)
            rec = recorded.get(topic, {}).get(seq)
            if rec is None:
                t["not_recorded"] += 1
            elif rec == data:
                t["identical"] += 1
            else:
                t["different"] += 1
        report["topics"][topic] = t
    # The server's clock (the `time` capability): the log times of the messages it sends,
    # non-decreasing, at most one per broadcast interval.
    times = cap.get("times", [])
    log_times = {lt for msgs in cap["messages"].values() for lt, _ in msgs}
    steps = [b - a for a, b in zip(times, times[1:])]
    report["capabilities"] = cap.get("capabilities")
    # (A message whose log time was broadcast may be one the server dropped for a slow
    # client: the times are checked against the span of the received log times.)
    lo, hi = (min(log_times), max(log_times)) if log_times else (0, 0)
    report["time"] = {
        "count": len(times),
        "monotonic": all(d >= 0 for d in steps),
        "outside_log_times": sum(1 for t in times if not lo <= t <= hi),
        "min_step_ns": min(steps) if steps else None,
    }
    print(json.dumps(report))


def main():
    mode, *args = sys.argv[1:]
    {"collect": collect, "read": read, "lean": lean, "stall": stall, "refused": refused, "compare": compare}[mode](*args)


if __name__ == "__main__":
    main()
