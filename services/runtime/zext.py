"""Zenoh's own serializer (``zenoh.ext``) for the few payloads other Zenoh programs define.

rmw_zenoh (ROS 2 over Zenoh, Jazzy and Kilted) attaches to every sample it publishes, with
zenoh-cpp's ``ext::Serializer``: the publisher's sequence number (int64, from 1), the source
timestamp (int64, system time in ns) and the publisher's GID (``std::array<uint8_t, 16>``, a
fixed-size array: no length prefix). ``zenoh.ext`` writes the same layout from a tuple of
``Int64, Int64`` and 16 ``UInt8`` (little-endian integers, 32 bytes in all; docs/ros2.md).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import zenoh
from zenoh.ext import Int64, UInt8, z_deserialize, z_serialize

GID_SIZE = 16
# The fixed-size array is a tuple of 16 UInt8 (a list or bytes would carry a length prefix).
_LAYOUT: Any = tuple[Int64, Int64, tuple[(UInt8,) * GID_SIZE]]  # type: ignore[misc,valid-type]


@dataclass(frozen=True)
class RmwAttachment:
    sequence_number: int
    source_timestamp_ns: int
    source_gid: bytes


def rmw_attachment(sequence_number: int, source_timestamp_ns: int, gid: bytes) -> bytes:
    """The attachment rmw_zenoh puts on a published sample."""
    if len(gid) != GID_SIZE:
        raise ValueError(f"a GID has {GID_SIZE} bytes, not {len(gid)}")
    value = (Int64(sequence_number), Int64(source_timestamp_ns), tuple(UInt8(b) for b in gid))
    return bytes(z_serialize(value).to_bytes())


def parse_rmw_attachment(data: bytes) -> RmwAttachment:
    """An rmw_zenoh attachment's fields; ``ValueError`` if it is not one."""
    if len(data) != 16 + GID_SIZE:  # the deserializer ignores what follows the layout
        raise ValueError(f"an rmw_zenoh attachment has {16 + GID_SIZE} bytes, not {len(data)}")
    try:
        seq, ts, gid = z_deserialize(_LAYOUT, zenoh.ZBytes(data))  # type: ignore[misc]
    except Exception as exc:  # zenoh raises ZError on short or long input
        raise ValueError(f"not an rmw_zenoh attachment: {exc}") from None
    return RmwAttachment(int(seq), int(ts), bytes(int(b) for b in gid))
