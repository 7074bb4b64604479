"""Off the host: a payload's wire form for the Zenoh bridge. No Zenoh import here: these
are plain bytes."""

from __future__ import annotations

import ctypes
from typing import Dict, Optional, Type, TypeVar

from .contract import CONTRACT_VERSION, SERVICES, Payload

T = TypeVar("T", bound=Payload)

# Off the host (the Zenoh bridge, docs/ipc-contract.md): a payload is its shared-memory
# bytes, encoded "application/octet-stream;<type name>", with the contract version as the
# attachment (4 bytes, u32 little-endian). No Zenoh import here: these are plain bytes.
WIRE_ENCODING = "application/octet-stream"
PAYLOAD_TYPES: Dict[str, Type[Payload]] = {cls.type_name(): cls for cls, _ in SERVICES.values()}


def wire_encoding(cls: Type[Payload]) -> str:
    """The Zenoh encoding of payload type `cls`."""
    return f"{WIRE_ENCODING};{cls.type_name()}"


def version_attachment() -> bytes:
    return CONTRACT_VERSION.to_bytes(4, "little")


def to_wire(value: ctypes.Structure) -> bytes:
    return bytes(value)


def from_wire(cls: Type[T], data: bytes, encoding: Optional[str] = None,
              attachment: Optional[bytes] = None) -> T:
    """A payload of type `cls` from its wire bytes; ValueError when the size, the encoding
    (if given) or the contract version (if given) is not `cls`'s."""
    if len(data) != ctypes.sizeof(cls):
        raise ValueError(f"{cls.type_name()}: {len(data)} bytes, expected {ctypes.sizeof(cls)}")
    if encoding is not None and encoding != wire_encoding(cls):
        raise ValueError(f"encoding {encoding!r}, expected {wire_encoding(cls)!r}")
    if attachment is not None and attachment != version_attachment():
        raise ValueError(f"contract version {int.from_bytes(attachment[:4], 'little')}, expected {CONTRACT_VERSION}")
    return cls.from_buffer_copy(data)
