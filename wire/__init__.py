"""Wire format shared by world and robots: field tables (schema), typed messages (types),
encode/decode pairs (messages, status), key expressions (keys)."""

from wire.messages import (
    MAX_MESSAGE_BYTES,
    SCHEMA_VERSION,
    WireError,
    decode_inbox,
    decode_outbox,
    encode,
    encode_inbox,
    encode_outbox,
    encode_truth,
    read_inbox,
    read_outbox,
    read_truth,
)
from wire.status import decode_status, encode_status
from wire.types import Broadcast, Inbox, Outbox, Status, Telemetry, Truth

__all__ = [
    "MAX_MESSAGE_BYTES",
    "SCHEMA_VERSION",
    "Broadcast",
    "Inbox",
    "Outbox",
    "Status",
    "Telemetry",
    "Truth",
    "WireError",
    "decode_inbox",
    "decode_outbox",
    "decode_status",
    "encode",
    "encode_inbox",
    "encode_outbox",
    "encode_status",
    "encode_truth",
    "read_inbox",
    "read_outbox",
    "read_truth",
]
