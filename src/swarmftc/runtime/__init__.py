"""The distributed runtime: one process per robot over Zenoh (wire format first)."""

from .wire import (
    WIRE_VERSION,
    Inbox,
    WireError,
    decode_estimate,
    encode_estimate,
)

__all__ = ["WIRE_VERSION", "Inbox", "WireError", "decode_estimate", "encode_estimate"]
