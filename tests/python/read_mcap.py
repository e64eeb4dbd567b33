"""Reads an MCAP recording with Foxglove's own Python reader and decodes
every protobuf message by the schema embedded in the file (and every JSON
one as JSON); prints, as JSON,
each channel's schema, encoding and message count, and the first message of
each protocol channel decoded to a dict."""

import json
import sys

from google.protobuf.json_format import MessageToDict
from mcap.decoder import DecoderFactory as McapDecoderFactory
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory


class JsonDecoderFactory(McapDecoderFactory):
    """Decodes ``json`` channels (``jsonschema`` schemas) to dicts."""

    def decoder_for(self, message_encoding, schema):
        if message_encoding != "json":
            return None
        return lambda data: json.loads(data)


def as_dict(decoded):
    return decoded if isinstance(decoded, dict) else MessageToDict(decoded)


def main(path):
    channels = {}
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory(), JsonDecoderFactory()])
        summary = reader.get_summary()
        for schema, channel, message, decoded in reader.iter_decoded_messages():
            entry = channels.setdefault(
                channel.topic,
                {
                    "schema": schema.name,
                    "encoding": channel.message_encoding,
                    "count": 0,
                },
            )
            entry["count"] += 1
            if "first" not in entry:
                entry["first"] = as_dict(decoded)
    stats = summary.statistics if summary else None
    print(
        json.dumps(
            {
                "channels": channels,
                "summary_message_count": stats.message_count if stats else None,
            }
        )
    )


if __name__ == "__main__":
    main(sys.argv[1])
