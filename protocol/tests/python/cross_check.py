"""Reads the project's wire format with Google's protobuf runtime and protoc,
knowing nothing but the schema file.

    cross_check.py PROTO_DIR decode ENVELOPE_FILE   -> prints the Command as JSON
    cross_check.py PROTO_DIR encode JSON_FILE OUT   -> writes an Envelope with that Command
"""

import json
import pathlib
import sys
import tempfile

from grpc_tools import protoc


def load_schema(proto_dir):
    out = tempfile.mkdtemp(prefix="ptgc-proto-")
    status = protoc.main(["protoc", f"-I{proto_dir}", f"--python_out={out}", "ptgc.proto"])
    if status != 0:
        sys.exit(f"protoc failed on {proto_dir}/ptgc.proto with status {status}")
    sys.path.insert(0, out)
    import ptgc_pb2

    return ptgc_pb2


def command_fields(command):
    return {
        "station_id": command.station_id,
        "seq": command.seq,
        "station_stamp_ns": command.station_stamp_ns,
        "steering": command.steering,
        "throttle": command.throttle,
        "brake": command.brake,
        "echo": (
            {"vehicle_stamp_ns": command.echo.vehicle_stamp_ns, "held_ns": command.echo.held_ns}
            if command.HasField("echo")
            else None
        ),
        "e_stop": command.e_stop,
        "deadman": command.deadman,
        "lease_token": command.lease_token,
        "reverse": command.reverse,
    }


def main():
    proto_dir, mode = sys.argv[1], sys.argv[2]
    schema = load_schema(proto_dir)
    if mode == "decode":
        envelope = schema.Envelope()
        envelope.ParseFromString(pathlib.Path(sys.argv[3]).read_bytes())
        body = envelope.WhichOneof("body")
        if body != "command":
            sys.exit(f"expected a command in the envelope, found {body}")
        print(json.dumps({
            "version": [envelope.version.major, envelope.version.minor],
            "command": command_fields(envelope.command),
        }))
    elif mode == "encode":
        fields = json.loads(pathlib.Path(sys.argv[3]).read_text())
        envelope = schema.Envelope()
        envelope.version.major = 1
        echo = fields.pop("echo")
        envelope.command.CopyFrom(schema.Command(**fields))
        if echo is not None:
            envelope.command.echo.CopyFrom(schema.Echo(**echo))
        pathlib.Path(sys.argv[4]).write_bytes(envelope.SerializeToString())
    else:
        sys.exit(f"unknown mode {mode!r}: use decode or encode")


if __name__ == "__main__":
    main()
