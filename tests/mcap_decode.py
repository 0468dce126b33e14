"""Decoding a hexmesh recording's messages by their channel's encoding, for the Python readers:
JSON, or protobuf by the schema the file carries (`mcap-protobuf-support`), as plain dicts and
lists with every field present.

    from mcap_decode import Decoder
    decode = Decoder()
    for schema, channel, message in make_reader(f).iter_messages():
        body = decode(schema, channel, message)
"""
import json

from mcap_protobuf.decoder import DecoderFactory


def as_dict(msg):
    """A protobuf message as plain values, every field present (defaults too)."""
    out = {}
    for field in msg.DESCRIPTOR.fields:
        v = getattr(msg, field.name)
        repeated = field.is_repeated if hasattr(field, "is_repeated") else field.label == field.LABEL_REPEATED
        if repeated:
            v = [as_dict(x) if field.message_type else x for x in v]
        elif field.message_type:
            v = as_dict(v) if msg.HasField(field.name) else None
        out[field.name] = v
    return out


class Decoder:
    """Decodes a message by its channel's encoding: JSON, or protobuf by the schema."""

    def __init__(self):
        self.factory = DecoderFactory()
        self.by_schema = {}

    def __call__(self, schema, channel, message):
        body = self.parse(schema, channel, message)
        return body if channel.message_encoding == "json" else as_dict(body)

    def parse(self, schema, channel, message):
        """The message as JSON values, or as the protobuf message itself (no conversion)."""
        if channel.message_encoding == "json":
            return json.loads(message.data)
        if channel.message_encoding != "protobuf" or schema is None:
            raise ValueError(f"unknown message encoding {channel.message_encoding!r}")
        d = self.by_schema.get(schema.id)
        if d is None:
            d = self.factory.decoder_for("protobuf", schema)
            self.by_schema[schema.id] = d
        return d(message.data)
