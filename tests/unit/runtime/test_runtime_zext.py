"""rmw_zenoh's sample attachment through zenoh.ext (services/runtime/zext.py).

rmw_zenoh (attachment_helpers.cpp) serialises, with zenoh-cpp's ext::Serializer, the sequence
number (int64), the source timestamp (int64) and the GID (std::array<uint8_t, 16>): 32 bytes,
integers little endian, the array without a length prefix.
"""

from __future__ import annotations

import pytest

from services.runtime.zext import parse_rmw_attachment, rmw_attachment


def test_layout_golden() -> None:
    gid = bytes(range(16))
    data = rmw_attachment(1, 1_700_000_000_000_000_000, gid)
    assert data.hex() == (
        "0100000000000000"  # sequence number 1
        + (1_700_000_000_000_000_000).to_bytes(8, "little").hex()
        + gid.hex()
    )


def test_round_trip() -> None:
    gid = bytes.fromhex("00ff" * 8)
    a = parse_rmw_attachment(rmw_attachment(2**62, -5, gid))
    assert (a.sequence_number, a.source_timestamp_ns, a.source_gid) == (2**62, -5, gid)


@pytest.mark.parametrize("data", [b"", bytes(31), bytes(33)])
def test_wrong_sizes_are_refused(data: bytes) -> None:
    with pytest.raises(ValueError, match="32 bytes"):
        parse_rmw_attachment(data)


def test_a_gid_has_16_bytes() -> None:
    with pytest.raises(ValueError, match="16 bytes"):
        rmw_attachment(1, 1, bytes(15))
