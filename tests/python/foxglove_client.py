"""An independent client of the Foxglove WebSocket protocol, subprotocol
``foxglove.websocket.v1`` (which the Foxglove SDK's servers call
``foxglove.sdk.v1``), written from the protocol's specification,
foxglove/ws-protocol docs/spec.md -- removed from main in July 2025 ("Remove
legacy spec"); its last text is at
https://github.com/foxglove/ws-protocol/blob/305d217eec5e38ff8d6b8e8b4f64d9d087193193/docs/spec.md
-- with only the ``websockets`` asyncio client and Google's ``protobuf``
runtime: no Foxglove code.

What it checks, against the spec's sections:

- the handshake selects subprotocol ``foxglove.websocket.v1`` (or
  ``foxglove.sdk.v1``) and the first
  message is a ``serverInfo`` (section "Server Info");
- every channel in an ``advertise``, whenever it comes (a server may advertise
  a channel only when its first message is logged), is subscribed at once
  with a fresh subscription id; ``unadvertise`` retires it ("Advertise",
  "Subscribe", "Unadvertise");
- every binary ``Message Data`` frame (opcode 0x01, u32 LE subscription id,
  u64 LE log time in ns, payload; "Binary messages") names a subscription it
  made and decodes by its channel's advertised schema alone: ``protobuf``
  channels by the base64 ``FileDescriptorSet`` in ``schema`` and the full
  message name in ``schemaName`` (parsed, not empty, no field the schema does
  not declare); ``json`` channels (``jsonschema``) as a JSON object. Anything
  else is an error naming the topic and the reason.

It ends with exit 0 once every ``--expect`` topic (without ``--expect``: every
advertised channel) has a decoded message and nothing failed, with exit 1 at
``--timeout`` naming what is missing (or on any decoding or protocol error),
and with exit 2 when it cannot connect. A JSON summary goes to stdout (and to
``--json-out``): the server's name and capabilities, and per topic its
schemaName, encoding, message and decoded counts, first log time and the
fields set in the first decoded message.

``--stall S``: once the expected topics (without ``--expect``: the advertised
channels) are subscribed, it stops reading for S seconds with the connection
open -- a receive queue of two frames and a small socket receive buffer, so
TCP backpressure reaches the server (no permessage-deflate, so the bytes held
back are the bytes sent) -- then reads for a moment to see whether the server
kept the connection (the summary's "stall"), closes and exits 0; exit 1 if the
expected topics were never advertised or something failed to decode. A viewer
that stops reading must not grow the server's memory.

``--read-for S``: once every expected topic is decoded, it goes on reading
and decoding everything for S seconds (or until the server closes): a viewer
at full rate, for the benchmark.

Usage: foxglove_client.py URL [--timeout S] [--expect TOPIC ...] [--stall S]
                          [--read-for S] [--json-out FILE]
"""

import argparse
import asyncio
import base64
import binascii
import json
import socket
import struct
import sys

import websockets
from google.protobuf import descriptor_pb2, descriptor_pool, message_factory
from google.protobuf import unknown_fields
from google.protobuf.message import DecodeError
from websockets.asyncio.client import connect

# The spec's name for the protocol, and the name the Foxglove SDK's servers
# (0.30 on) negotiate for the same v1 messages (inline schemas in
# ``advertise``); either is accepted, nothing else.
SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01  # server binary opcodes, spec "Binary messages"
TIME = 0x02
MESSAGE_DATA_HEADER = struct.Struct("<BIQ")  # opcode, subscription id, log time
TIME_FRAME = struct.Struct("<BQ")
MAX_ERRORS = 50  # distinct (topic, reason) pairs kept in the summary
STALL_RCVBUF = 64 * 1024
AFTER_STALL_READ_S = 1.0


class SchemaError(Exception):
    """A channel's advertised schema cannot be turned into a decoder."""


class PayloadError(Exception):
    """A message payload does not decode by its channel's schema."""


class ConnectError(Exception):
    """No usable Foxglove connection could be opened (exit 2)."""


def protobuf_decoder(schema_name, schema):
    """A payload decoder built from a base64 FileDescriptorSet alone."""
    try:
        fds = descriptor_pb2.FileDescriptorSet.FromString(
            base64.b64decode(schema, validate=True)
        )
    except (binascii.Error, ValueError) as e:
        raise SchemaError(f"schema is not base64: {e}") from None
    except DecodeError as e:
        raise SchemaError(f"schema is not a FileDescriptorSet: {e}") from None
    files = {f.name: f for f in fds.file}
    pool = descriptor_pool.DescriptorPool()
    added = set()

    def add(name, importers):
        if name in added:
            return
        if name not in files:
            raise SchemaError(
                f"{importers[-1]} imports {name}, which the FileDescriptorSet lacks"
            )
        if name in importers:
            raise SchemaError(f"import cycle through {name}")
        for dep in files[name].dependency:
            add(dep, importers + (name,))
        try:
            pool.Add(files[name])
        except (TypeError, ValueError) as e:
            raise SchemaError(f"cannot load {name}: {e}") from None
        added.add(name)

    for name in files:
        add(name, ())
    try:
        descriptor = pool.FindMessageTypeByName(schema_name.lstrip("."))
    except KeyError:
        raise SchemaError(
            f"schemaName {schema_name!r} is not a message of the FileDescriptorSet"
        ) from None
    cls = message_factory.GetMessageClass(descriptor)

    def decode(payload):
        try:
            msg = cls.FromString(payload)
        except DecodeError as e:
            raise PayloadError(f"protobuf parse failed: {e}") from None
        if msg.ByteSize() == 0 and not msg.ListFields():
            raise PayloadError("decoded to an empty message (no field set)")
        unknown = undeclared_fields(msg, schema_name)
        if unknown:
            raise PayloadError(
                "payload has fields the schema does not declare: " + ", ".join(unknown)
            )
        return [field.name for field, _ in msg.ListFields()]

    return decode


def is_repeated(field):
    # protobuf 7 drops FieldDescriptor.label for is_repeated (added in 5.x).
    if hasattr(field, "is_repeated"):
        return field.is_repeated
    return field.label == field.LABEL_REPEATED


def undeclared_fields(msg, path):
    """Field numbers in msg, at any depth, that its descriptor does not declare."""
    found = [f"{path}#{f.field_number}" for f in unknown_fields.UnknownFieldSet(msg)]
    for field, value in msg.ListFields():
        if field.message_type is None:
            continue
        sub = f"{path}.{field.name}"
        if field.message_type.GetOptions().map_entry:
            if field.message_type.fields_by_name["value"].message_type is not None:
                for v in value.values():
                    found += undeclared_fields(v, sub)
        elif is_repeated(field):
            for v in value:
                found += undeclared_fields(v, sub)
        else:
            found += undeclared_fields(value, sub)
    return found


def json_decoder(schema):
    """A payload decoder for JSON channels: each message a JSON object."""
    if schema:
        try:
            json.loads(schema)
        except ValueError as e:
            raise SchemaError(f"schema is not a JSON Schema document: {e}") from None

    def decode(payload):
        try:
            value = json.loads(payload.decode("utf-8"))
        except (UnicodeDecodeError, ValueError) as e:
            raise PayloadError(f"not JSON: {e}") from None
        if not isinstance(value, dict):
            raise PayloadError(f"JSON payload is a {type(value).__name__}, not an object")
        return sorted(value)

    return decode


def make_decoder(channel):
    encoding = channel.get("encoding")
    schema_encoding = channel.get("schemaEncoding")
    schema = channel.get("schema", "")
    if encoding == "protobuf":
        if schema_encoding not in (None, "protobuf"):
            raise SchemaError(f"protobuf channel with schemaEncoding {schema_encoding!r}")
        return protobuf_decoder(channel.get("schemaName", ""), schema)
    if encoding == "json":
        if schema_encoding not in (None, "jsonschema"):
            raise SchemaError(f"json channel with schemaEncoding {schema_encoding!r}")
        return json_decoder(schema)
    raise SchemaError(f"encoding {encoding!r} is not one this client decodes")


class Client:
    def __init__(self, expect):
        self.expect = list(dict.fromkeys(expect))
        self.server = None
        self.first_op = None
        self.channels = {}  # advertised channel id -> channel dict, while advertised
        self.subscriptions = {}  # subscription id -> (channel dict, decoder or None)
        self.subscribed = {}  # advertised channel id -> subscription id
        self.next_subscription = 1
        self.topics = {}
        self.errors = {}  # (topic, reason) -> count
        self.errors_left_out = 0  # errors past MAX_ERRORS distinct ones
        self.statuses = []
        self.time_frames = 0
        self.other_frames = 0

    # -- bookkeeping ------------------------------------------------------

    def error(self, topic, reason):
        key = (topic, reason)
        if key in self.errors:
            self.errors[key] += 1
        elif len(self.errors) < MAX_ERRORS:
            self.errors[key] = 1
            print(f"error: {topic or '(protocol)'}: {reason}", file=sys.stderr)
        else:
            self.errors_left_out += 1

    def topic_entry(self, channel):
        return self.topics.setdefault(
            channel["topic"],
            {
                "channel_id": channel["id"],
                "schemaName": channel.get("schemaName"),
                "encoding": channel.get("encoding"),
                "schemaEncoding": channel.get("schemaEncoding"),
                "messages": 0,
                "decoded": 0,
                "first_log_time_ns": None,
                "first_fields": None,
            },
        )

    def wanted(self):
        """The topics that must each have a decoded message."""
        if self.expect:
            return self.expect
        return sorted({c["topic"] for c in self.channels.values()})

    def missing(self):
        return [
            t
            for t in self.wanted()
            if t not in self.topics or self.topics[t]["decoded"] == 0
        ]

    def done(self):
        return bool(self.wanted()) and not self.missing()

    def all_subscribed(self):
        advertised = {c["topic"] for c in self.channels.values()}
        if self.expect:
            return all(t in advertised for t in self.expect)
        return bool(advertised)

    # -- protocol ---------------------------------------------------------

    async def handle_text(self, ws, text):
        try:
            msg = json.loads(text)
        except ValueError as e:
            self.error(None, f"text frame is not JSON: {e}")
            return
        if not isinstance(msg, dict) or not isinstance(msg.get("op"), str):
            self.error(None, "text frame is not a JSON object with a string 'op'")
            return
        op = msg["op"]
        if self.first_op is None:
            self.first_op = op
            if op != "serverInfo":
                self.error(None, f"first message is {op!r}, not serverInfo")
        if op == "serverInfo":
            self.server = {
                "name": msg.get("name"),
                "capabilities": msg.get("capabilities"),
                "supportedEncodings": msg.get("supportedEncodings"),
                "sessionId": msg.get("sessionId"),
            }
        elif op == "advertise":
            await self.advertise(ws, msg.get("channels"))
        elif op == "unadvertise":
            for cid in msg.get("channelIds") or []:
                self.channels.pop(cid, None)
                self.subscribed.pop(cid, None)
        elif op == "status":
            self.statuses.append({"level": msg.get("level"), "message": msg.get("message")})
            print(f"server status {msg.get('level')}: {msg.get('message')}", file=sys.stderr)

    async def advertise(self, ws, channels):
        if not isinstance(channels, list):
            self.error(None, "advertise without a 'channels' array")
            return
        subscribe = []
        for channel in channels:
            if not isinstance(channel, dict) or not isinstance(channel.get("id"), int) \
                    or not isinstance(channel.get("topic"), str):
                self.error(None, f"advertised channel without id and topic: {channel!r}")
                continue
            cid = channel["id"]
            if cid in self.subscribed:
                continue  # already advertised and subscribed
            self.channels[cid] = channel
            self.topic_entry(channel)
            try:
                decoder = make_decoder(channel)
            except SchemaError as e:
                self.error(channel["topic"], f"schema: {e}")
                decoder = None
            sid = self.next_subscription
            self.next_subscription += 1
            self.subscriptions[sid] = (channel, decoder)
            self.subscribed[cid] = sid
            subscribe.append({"id": sid, "channelId": cid})
        if subscribe:
            await ws.send(json.dumps({"op": "subscribe", "subscriptions": subscribe}))

    def handle_binary(self, data):
        if not data:
            self.error(None, "empty binary frame")
            return
        opcode = data[0]
        if opcode == TIME:
            if len(data) != TIME_FRAME.size:
                self.error(None, f"time frame of {len(data)} bytes, not {TIME_FRAME.size}")
            self.time_frames += 1
            return
        if opcode != MESSAGE_DATA:
            self.other_frames += 1
            return
        if len(data) < MESSAGE_DATA_HEADER.size:
            self.error(None, f"message data frame of {len(data)} bytes, shorter than its header")
            return
        _, sid, log_time = MESSAGE_DATA_HEADER.unpack_from(data)
        if sid not in self.subscriptions:
            self.error(None, f"message data for subscription {sid}, which this client never made")
            return
        channel, decoder = self.subscriptions[sid]
        entry = self.topic_entry(channel)
        entry["messages"] += 1
        if decoder is None:
            return  # the schema error is already reported
        try:
            fields = decoder(data[MESSAGE_DATA_HEADER.size:])
        except PayloadError as e:
            self.error(channel["topic"], str(e))
            return
        entry["decoded"] += 1
        if entry["first_log_time_ns"] is None:
            entry["first_log_time_ns"] = log_time
            entry["first_fields"] = fields

    async def handle(self, ws, frame):
        if isinstance(frame, str):
            await self.handle_text(ws, frame)
        else:
            self.handle_binary(frame)

    async def read_until(self, ws, condition):
        while not condition():
            await self.handle(ws, await ws.recv())

    # -- summary ----------------------------------------------------------

    def summary(self, url, result, stall=None):
        out = {
            "url": url,
            "result": result,
            "server": self.server,
            "topics": self.topics,
            "missing": self.missing(),
            "errors": [
                {"topic": t, "reason": r, "count": n} for (t, r), n in self.errors.items()
            ],
            "errors_left_out": self.errors_left_out,
            "status_messages": self.statuses,
            "time_frames": self.time_frames,
            "other_binary_frames": self.other_frames,
        }
        if stall is not None:
            out["stall"] = stall
        return out


async def open_connection(url, stalling):
    try:
        ws = await connect(
            url,
            subprotocols=SUBPROTOCOLS,
            max_size=None,
            compression=None,  # so that backpressure counts the bytes the server sends
            # When stalling, two frames may wait; past that the transport stops
            # reading and the kernel's buffers fill up to the server.
            max_queue=(1, 0) if stalling else 64,
            ping_interval=None,  # a stalled reader would miss its own pongs
            close_timeout=2,
            open_timeout=10,
        )
    except ConnectionRefusedError:
        raise ConnectError(f"cannot connect to {url}: connection refused") from None
    except websockets.InvalidURI as e:
        raise ConnectError(f"not a WebSocket URL: {e}") from None
    except websockets.InvalidHandshake as e:
        raise ConnectError(f"WebSocket handshake with {url} failed: {e}") from None
    except (OSError, asyncio.TimeoutError) as e:
        raise ConnectError(f"cannot connect to {url}: {e or 'timed out'}") from None
    if ws.subprotocol not in SUBPROTOCOLS:
        await ws.close()
        raise ConnectError(
            f"server selected subprotocol {ws.subprotocol!r}, not one of {SUBPROTOCOLS}"
        )
    if stalling:
        sock = ws.transport.get_extra_info("socket")
        if sock is not None:
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, STALL_RCVBUF)
    return ws


async def stall(ws, client, seconds):
    """Read nothing for `seconds`, then see whether the connection survived."""
    before = sum(t["messages"] for t in client.topics.values())
    await asyncio.sleep(seconds)
    report = {"seconds": seconds, "messages_before": before}
    frames = 0
    try:
        async with asyncio.timeout(AFTER_STALL_READ_S):
            while True:
                await client.handle(ws, await ws.recv())
                frames += 1
    except TimeoutError:
        report["connection_open_after"] = True
    except websockets.ConnectionClosed as e:
        report["connection_open_after"] = False
        report["closed_by_server"] = f"code {e.rcvd.code if e.rcvd else None}: " \
            f"{e.rcvd.reason if e.rcvd else 'no close frame'}"
    report["frames_read_after"] = frames
    return report


async def keep_reading(ws, client, seconds):
    """Go on reading and decoding everything for `seconds`, or until the
    server ends the session."""
    try:
        async with asyncio.timeout(seconds):
            while True:
                await client.handle(ws, await ws.recv())
    except (TimeoutError, websockets.ConnectionClosed):
        pass


async def run(args):
    client = Client(args.expect or [])
    stalling = args.stall is not None
    ws = await open_connection(args.url, stalling)
    result, stall_report = "ok", None
    try:
        async with asyncio.timeout(args.timeout):
            await client.read_until(ws, client.all_subscribed if stalling else client.done)
    except TimeoutError:
        result = "timeout"
    except websockets.ConnectionClosed as e:
        result = "closed"
        print(f"the server closed the connection: {e}", file=sys.stderr)
    if result == "ok" and stalling:
        stall_report = await stall(ws, client, args.stall)
    elif result == "ok" and args.read_for:
        await keep_reading(ws, client, args.read_for)
    await ws.close()
    if result == "ok" and client.errors:
        result = "errors"

    text = json.dumps(client.summary(args.url, result, stall_report), indent=2)
    print(text)
    if args.json_out:
        with open(args.json_out, "w") as f:
            f.write(text + "\n")

    if result == "timeout":
        advertised = {c["topic"] for c in client.channels.values()}
        for topic in client.missing() or ["(any channel)"]:
            if topic not in advertised:
                why = "never advertised"
            elif stalling:
                continue  # advertised and subscribed is all a stall waits for
            else:
                why = "advertised, but no decoded message"
            print(f"missing: {topic}: {why} within {args.timeout:g} s", file=sys.stderr)
    if client.errors:
        total = sum(client.errors.values()) + client.errors_left_out
        print(f"{total} decoding/protocol error(s)", file=sys.stderr)
    return 0 if result == "ok" else 1


def main(argv=None):
    parser = argparse.ArgumentParser(
        description="Check a Foxglove WebSocket server (foxglove.websocket.v1) "
        "by decoding what it streams with its advertised schemas alone."
    )
    parser.add_argument("url", help="ws://host:port of the server")
    parser.add_argument("--timeout", type=float, default=20.0,
                        help="seconds to wait for every expected topic (default 20)")
    parser.add_argument("--expect", nargs="+", action="extend", metavar="TOPIC",
                        help="topics that must each have a decoded message "
                        "(default: every advertised channel)")
    parser.add_argument("--stall", type=float, metavar="S",
                        help="once subscribed, read nothing for S seconds, then close")
    parser.add_argument("--read-for", type=float, metavar="S",
                        help="once every expected topic is decoded, go on reading and "
                        "decoding everything for S seconds (or until the server closes)")
    parser.add_argument("--json-out", metavar="FILE", help="also write the summary here")
    args = parser.parse_args(argv)
    try:
        return asyncio.run(run(args))
    except ConnectError as e:
        print(e, file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
