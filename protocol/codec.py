"""The one msgpack codec of the wire.

``encode`` turns a message into bytes; ``decode`` turns bytes into a message of one of the kinds a
channel expects, or raises ``ProtocolError`` with a reason a person can read. Nothing else escapes
``decode``: not msgpack's errors, not pydantic's, not a RecursionError from hostile nesting.

The encoded form is a msgpack map: ``{"kind": ..., "v": 1, <fields>}`` with fields in declaration
order, floats as float64, nested models as maps. That makes a payload readable by any msgpack
client (``msgpack.unpackb(sample.payload.to_bytes())``) without our code.

Decoding accepts only maps in that canonical form: each value present must already have the
field's wire type (an int where a float is declared is fine; a string, a bool or a float where a
number or an int is declared is not), so pydantic's lax coercions never turn ``"1.5"`` or ``True``
into a number on the wire, while Python callers may still construct models leniently.

Evolution within v1 is additive (docs/contracts.md): fields missing from the map take their
defaults, and fields this build does not know (a newer v1 sender's) are ignored at every level,
after the size and depth limits have been applied to the whole payload. The encoder emits only the
declared fields.
"""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any, TypeVar

import msgpack
from pydantic import BaseModel, ValidationError

from protocol.base import PROTOCOL_VERSION, Message
from protocol.errors import ErrorCode, ProtocolError
from protocol.fast import encode_wire as _fast_encode
from protocol.fast import try_check as _fast_check
from protocol.fast import try_decode as _fast_decode

MAX_PAYLOAD_BYTES = 4 * 1024 * 1024  # 4 MiB: a whole-database dump stays under this
MAX_DEPTH = 16

M = TypeVar("M", bound=Message)

_REGISTRY: dict[str, type[Message]] = {}


def register(*models: type[Message]) -> None:
    """Make message classes decodable by their ``kind``."""
    for model in models:
        kind = model.model_fields["kind"].default
        if not isinstance(kind, str):
            raise TypeError(f"{model.__name__} has no literal default kind")
        if kind in _REGISTRY and _REGISTRY[kind] is not model:
            raise TypeError(f"kind {kind!r} registered twice ({_REGISTRY[kind].__name__})")
        _REGISTRY[kind] = model


def registered_kinds() -> dict[str, type[Message]]:
    return dict(_REGISTRY)


def to_wire(message: BaseModel) -> dict[str, Any]:
    """The map that goes on the wire (kind and v first)."""
    data = message.model_dump(mode="python")
    head = {k: data.pop(k) for k in ("kind", "v") if k in data}
    return head | data


def encode(message: Message) -> bytes:
    return _within_limit(msgpack.packb(to_wire(message), use_bin_type=True), message)


def _within_limit(payload: bytes, message: Any) -> bytes:
    """``payload``, or OVERSIZE if it is over the wire's limit."""
    if len(payload) > MAX_PAYLOAD_BYTES:
        kind = getattr(message, "kind", type(message).__name__)
        raise ProtocolError(
            ErrorCode.OVERSIZE, f"{kind} encodes to {len(payload)} bytes > {MAX_PAYLOAD_BYTES}"
        )
    return payload


def _unpack_bytes(data: bytes | bytearray | memoryview) -> Any:
    """msgpack decode with the wire's size limits (the depth is checked by the callers)."""
    if not isinstance(data, bytes | bytearray | memoryview):
        raise ProtocolError(ErrorCode.BAD_BYTES, f"payload is {type(data).__name__}, not bytes")
    if len(data) > MAX_PAYLOAD_BYTES:
        raise ProtocolError(
            ErrorCode.OVERSIZE,
            f"payload of {len(data)} bytes exceeds the limit of {MAX_PAYLOAD_BYTES}",
        )
    if len(data) == 0:
        raise ProtocolError(ErrorCode.BAD_BYTES, "payload is empty")
    try:
        obj = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True, use_list=True)
    except UnicodeDecodeError as exc:
        # msgpack decodes each string as UTF-8, and Python's message counts its position within
        # that string, not the payload: "can't decode byte 0xbc in position 0" once passed for a
        # sample starting with 0xbc (docs/deploy.md, "The 0xbc sample"). Say which it is.
        bad = exc.object[exc.start : exc.start + 1].hex()
        raise ProtocolError(
            ErrorCode.BAD_BYTES,
            f"a string in the payload is not UTF-8: byte 0x{bad} at offset {exc.start} of the "
            f"{len(exc.object)}-byte string ({exc.reason}); {_head(data)}",
        ) from None
    except (msgpack.ExtraData, ValueError, TypeError, msgpack.UnpackException) as exc:
        raise ProtocolError(
            ErrorCode.BAD_BYTES, f"payload is not one msgpack value: {exc}; {_head(data)}"
        ) from None
    except RecursionError:
        raise ProtocolError(ErrorCode.BAD_BYTES, "payload nests too deeply") from None
    return obj


def _head(data: bytes | bytearray | memoryview) -> str:
    """The size and first bytes of a payload refused as bytes, for the log line and the reply:
    enough to tell a truncated, concatenated or foreign payload from a bad one of ours."""
    return f"the payload is {len(data)} bytes, starting {bytes(data[:16]).hex()}"


def unpack(data: bytes | bytearray | memoryview) -> Any:
    """Raw msgpack decode with the wire's limits (for documented maps that are not models)."""
    obj = _unpack_bytes(data)
    if _depth(obj) > MAX_DEPTH:
        raise ProtocolError(ErrorCode.BAD_BYTES, f"payload nests deeper than {MAX_DEPTH} levels")
    return obj


def _model_of(obj: Any, expect: Iterable[type[M]] | None) -> tuple[str, type[Message]]:
    """The kind and model an unpacked payload names, checked against ``expect``."""
    if not isinstance(obj, dict):
        raise ProtocolError(ErrorCode.BAD_SHAPE, f"payload is a {type(obj).__name__}, not a map")
    kind = obj.get("kind")
    version = obj.get("v")
    # type-exact: True == 1 and 1.0 == 1 in Python, but neither is version 1 on the wire
    if type(version) is not int or version != PROTOCOL_VERSION:
        raise ProtocolError(
            ErrorCode.BAD_VERSION,
            f"message of protocol version {version!r}; this build speaks version {PROTOCOL_VERSION}",
        )
    allowed = {m.model_fields["kind"].default: m for m in expect} if expect else _REGISTRY
    model = allowed.get(kind) if isinstance(kind, str) else None
    if model is None:
        names = ", ".join(sorted(str(k) for k in allowed))
        raise ProtocolError(ErrorCode.UNKNOWN_KIND, f"kind {kind!r} is not one of: {names}")
    return str(kind), model  # a str: no model is found for any other kind


def decode(data: bytes | bytearray | memoryview, expect: Iterable[type[M]] | None = None) -> M:
    """Decode one message; ``expect`` limits the kinds this channel accepts."""
    if expect is not None and isinstance(data, bytes) and len(data) <= MAX_PAYLOAD_BYTES:
        # the per-cycle messages' compiled path (protocol/fast.py): what it refuses comes here
        fast = _fast_decode(data, expect)
        if fast is not None:
            return fast
    obj = unpack(data)
    kind, model = _model_of(obj, expect)
    try:
        message = model.model_validate(obj)
        wire = to_wire(message)
        # Our encoder's bytes are canonical: when the payload is exactly what encoding the
        # validated message gives, the walk below cannot find anything (models refuse NaN, the
        # one value unequal to itself), so it runs only for bytes from other encoders.
        same = msgpack.packb(wire, use_bin_type=True) == data
        mismatch = None if same else _non_canonical(obj, wire, ())
    except ValidationError as exc:
        raise ProtocolError(ErrorCode.INVALID, f"{kind}: {_explain(exc)}") from None
    except RecursionError:
        raise ProtocolError(ErrorCode.BAD_BYTES, "payload nests too deeply") from None
    if mismatch is not None:
        raise ProtocolError(ErrorCode.INVALID, f"{kind}: {mismatch}")
    return message  # type: ignore[return-value]


def check_fast(data: bytes | bytearray | memoryview, model: type[Message]) -> Any | None:
    """The payload's fields, validated by ``model``'s compiled path (protocol/fast.py), without
    the message built: a msgspec Struct with the model's field names. None when that path does
    not take the bytes; ``decode`` then gives the answer (it accepts whatever this accepts, as
    the same message). For a reader that keeps the bytes themselves (the tracker's truth frames)."""
    if isinstance(data, bytes) and len(data) <= MAX_PAYLOAD_BYTES:
        return _fast_check(data, model)
    return None


def decode_strict(data: bytes | bytearray | memoryview, expect: Iterable[type[M]]) -> M:
    """``decode`` for hot paths (the VT store's write batches): the same acceptance, reached by
    pydantic's strict validation (no string for a number, no bool or float for an int, no bytes
    for a string; an int for a float is fine) instead of re-encoding the validated message and
    comparing; map keys must be strings (unknown ones are ignored, as in ``decode``). One walk of
    the payload's containers checks the depth limit and the key types together.
    tests/unit/protocol/test_protocol_codec.py checks that both decoders agree on hostile input."""
    obj = _unpack_bytes(data)
    depth, bad_key = _depth_keys(obj, 0)
    if depth > MAX_DEPTH:
        raise ProtocolError(ErrorCode.BAD_BYTES, f"payload nests deeper than {MAX_DEPTH} levels")
    kind, model = _model_of(obj, expect)
    if bad_key is not None:
        raise ProtocolError(ErrorCode.INVALID, f"{kind}: unexpected key {bad_key!r}")
    try:
        message = model.model_validate(obj, strict=True)
    except ValidationError as exc:
        raise ProtocolError(ErrorCode.INVALID, f"{kind}: {_explain(exc)}") from None
    return message  # type: ignore[return-value]


def _depth_keys(obj: Any, level: int) -> tuple[int, object]:
    """``_depth`` and the first map key that is not a string (None if every key is one).
    msgpack builds plain dicts and lists, so exact type tests do (twice as fast as isinstance
    with a union, on the VT store's hot path)."""
    if level > MAX_DEPTH:
        return level, None
    t = type(obj)
    bad: object = None
    if t is dict:
        for k in obj:
            if type(k) is not str:
                bad = k
                break
        items: Any = obj.values()
    elif t is list:
        items = obj
    else:
        return level, None
    deepest = level + 1
    for v in items:
        tv = type(v)
        if tv is dict or tv is list:
            d, b = _depth_keys(v, level + 1)
            if bad is None:
                bad = b
            if d > deepest:
                deepest = d
                if deepest > MAX_DEPTH:
                    break
    return deepest, bad


def _non_canonical(wire: Any, value: Any, path: tuple[str, ...]) -> str | None:
    """Why ``wire`` is not the canonical encoding of the validated ``value``, or None if it is."""
    where = ".".join(path) or "(message)"
    if isinstance(wire, dict):
        if not isinstance(value, dict):
            return f"{where}: a map is not valid here"
        for k, v in wire.items():
            if k not in value:
                if isinstance(k, str):
                    continue  # a field of a newer v1: ignored (docs/contracts.md, evolution)
                return f"{where}: unexpected key {k!r}"
            if (why := _non_canonical(v, value[k], (*path, str(k)))) is not None:
                return why
        return None
    if isinstance(wire, list):
        if not isinstance(value, list | tuple) or len(value) != len(wire):
            return f"{where}: an array is not valid here"
        for i, (w, v) in enumerate(zip(wire, value, strict=True)):
            if (why := _non_canonical(w, v, (*path, str(i)))) is not None:
                return why
        return None
    if type(wire) is int and type(value) is float:
        return None  # an integral float may be packed as an int by other encoders
    if type(wire) is not type(value) or wire != value:
        return (
            f"{where}: {type(wire).__name__} {_short(wire)} is not a valid {type(value).__name__}"
        )
    return None


def _short(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _explain(exc: ValidationError) -> str:
    parts = []
    for err in exc.errors()[:3]:
        where = ".".join(str(p) for p in err["loc"]) or "(message)"
        parts.append(f"{where}: {err['msg']}")
    more = exc.error_count() - len(parts)
    return "; ".join(parts) + (f" (and {more} more)" if more > 0 else "")


def _depth(obj: Any, level: int = 0) -> int:
    """Nesting depth of ``obj`` seen from ``level`` (a container one deeper than its items),
    stopping once past MAX_DEPTH; leaves are not visited one call each (this runs on every
    payload received)."""
    if level > MAX_DEPTH:
        return level
    if isinstance(obj, dict):
        items: Any = obj.values()
    elif isinstance(obj, list):
        items = obj
    else:
        return level
    deepest = level + 1
    for v in items:
        if isinstance(v, dict | list):
            deepest = max(deepest, _depth(v, level + 1))
            if deepest > MAX_DEPTH:
                break
    return deepest


def encode_wire(message: Any) -> bytes:
    """``encode`` of a message built as the Structs of ``protocol.fast.wire`` (a sender that
    skips the pydantic models): the same bytes, the same size limit."""
    return _within_limit(_fast_encode(message), message)
