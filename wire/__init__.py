"""Wire format shared by world and robots: message types, encode/decode, key expressions."""

from wire.messages import (
    MAX_MESSAGE_BYTES,
    SCHEMA_VERSION,
    WireError,
    decode_inbox,
    decode_outbox,
    encode,
)

__all__ = [
    "MAX_MESSAGE_BYTES",
    "SCHEMA_VERSION",
    "WireError",
    "decode_inbox",
    "decode_outbox",
    "encode",
]
