"""A compiled decoder for the per-cycle messages: same acceptance, a fraction of the Python.

Each cycle the world decodes command batches and the agents an observation batch; the tracker
decodes a truth frame. ``codec.decode`` unpacks with msgpack, walks the depth, validates with
pydantic and re-encodes to check the canonical form, ~4 passes over the payload in Python
(docs/performance.md, "The bus's Python tax"). Here msgspec decodes and validates the same bytes
in one compiled pass into a Struct derived from the pydantic model (same fields, same bounds,
same pattern), and the pydantic message is then assembled from the validated values without a
second validation.

The fast path accepts a strict subset of what ``codec.decode`` accepts: a map with exactly the
declared fields at every level (what our encoder emits), each already of its wire type. Anything
else -- a missing or unknown field, a bound broken, bad bytes -- is left to ``codec.decode``,
which then gives its usual answer and error message. So hostile input is refused with the same
``ProtocolError`` as before, and an accepted message is equal to what ``codec.decode`` returns
(tests/unit/protocol/test_protocol_fast.py checks both on hostile and random payloads). With
exact fields the nesting is the schema's (3 levels), within ``codec.MAX_DEPTH``.

``CPT_FAST_CODEC=0`` turns the path off (bench/bus_cuts.py measures both sides).
"""

from __future__ import annotations

import os
import types
import typing
from collections.abc import Callable
from typing import Annotated, Any, Literal, TypeVar, Union, get_args, get_origin

import annotated_types
import msgspec
from pydantic import BaseModel

M = TypeVar("M", bound=BaseModel)

ENABLED = os.environ.get("CPT_FAST_CODEC", "1") != "0"

_SET = object.__setattr__
# Field types msgspec checks as pydantic's strict wire does (protocol/codec.py): bytes only from
# msgpack's bin, never from a string.
_PLAIN = (int, float, str, bool, bytes)


def _bounds(metadata: list[Any]) -> dict[str, Any]:
    """msgspec.Meta arguments for a pydantic field's constraints (refusing any we don't map)."""
    meta: dict[str, Any] = {}
    for m in metadata:
        if isinstance(m, annotated_types.Ge):
            meta["ge"] = m.ge
        elif isinstance(m, annotated_types.Le):
            meta["le"] = m.le
        elif isinstance(m, annotated_types.MaxLen):
            meta["max_length"] = m.max_length
        elif isinstance(m, annotated_types.MinLen):
            meta["min_length"] = m.min_length
        elif type(m).__name__ == "_PydanticGeneralMetadata" and set(vars(m)) == {"pattern"}:
            pattern: str = m.pattern
            # pydantic's (Rust) regex: $ is the end of the text; Python's re also matches $
            # before a final newline, \Z does not.
            if pattern.endswith("$"):
                pattern = pattern[:-1] + r"\Z"
            meta["pattern"] = pattern
        else:
            raise TypeError(f"no msgspec equivalent for the constraint {m!r}")
    return meta


class _Plan:
    """How to turn one validated Struct back into its pydantic model: per field, None (a plain
    value) or the nested model's plan (applied to each item of a list)."""

    def __init__(self, model: type[BaseModel]) -> None:
        self.model = model
        self.nested: dict[str, tuple[_Plan, bool]] = {}  # field -> (plan, is a list)
        fields: list[tuple[str, Any]] = []
        names = list(model.model_fields)
        for name in names:
            info = model.model_fields[name]
            if info.alias not in (None, name):
                raise TypeError(f"{model.__name__}.{name}: aliases are not supported")
            fields.append((name, self._type(name, info.annotation, info.metadata)))
        self.struct: type[msgspec.Struct] = msgspec.defstruct(
            f"Fast{model.__name__}", fields, forbid_unknown_fields=True, frozen=True
        )
        self.names = tuple(names)

    def _type(self, name: str, annotation: Any, metadata: list[Any]) -> Any:
        origin = get_origin(annotation)
        meta = _bounds(metadata)
        if annotation in _PLAIN:
            base: Any = annotation
        elif origin is Literal:
            base = annotation
        elif origin is list and get_args(annotation)[0] in _PLAIN:
            base = annotation  # e.g. a TruthBatch's frames, list[bytes]: plain values
        elif origin is list:
            (item,) = get_args(annotation)
            if not (isinstance(item, type) and issubclass(item, BaseModel)):
                raise TypeError(f"list of {item!r} is not supported")
            plan = _Plan(item)
            self.nested[name] = (plan, True)
            base = list[plan.struct]  # type: ignore[name-defined]
        elif isinstance(annotation, type) and issubclass(annotation, BaseModel):
            plan = _Plan(annotation)
            self.nested[name] = (plan, False)
            base = plan.struct
        elif origin in (Union, types.UnionType):
            args = get_args(annotation)
            if len(args) != 2 or type(None) not in args:
                raise TypeError(f"union {annotation!r} is not supported")
            (inner,) = (a for a in args if a is not type(None))
            inner_meta: list[Any] = []
            if get_origin(inner) is Annotated:
                inner, *extra = get_args(inner)
                for e in extra:
                    inner_meta += getattr(e, "metadata", [e])
            return typing.Optional[self._type(name, inner, inner_meta)]  # noqa: UP045
        else:
            raise TypeError(f"{self.model.__name__}.{name}: {annotation!r} is not supported")
        return Annotated[base, msgspec.Meta(**meta)] if meta else base

    def build(self, s: Any) -> BaseModel:
        """The pydantic model of a validated Struct, assembled as ``model_construct`` does (every
        field set, no extras, no private state), without its per-field Python overhead."""
        values = {n: getattr(s, n) for n in self.names}
        for name, (plan, many) in self.nested.items():
            v = values[name]
            if many:
                values[name] = [plan.build(x) for x in v]
            elif v is not None:
                values[name] = plan.build(v)
        return _assembled(self.model, values, set(self.names))


def _assembled(model: type[M], values: dict[str, Any], fields_set: set[str]) -> M:
    """The model with ``values`` as its fields, set as ``model_construct`` sets them."""
    m = model.__new__(model)
    _SET(m, "__dict__", values)
    _SET(m, "__pydantic_fields_set__", fields_set)
    _SET(m, "__pydantic_extra__", None)
    _SET(m, "__pydantic_private__", None)
    return m


# Per model: every field in the model's order with its default (``_REQUIRED`` for a field
# without one), and the fields whose default comes from a factory.
_TEMPLATES: dict[type[BaseModel], tuple[dict[str, Any], dict[str, Callable[[], Any]]]] = {}
_REQUIRED = object()


def construct(model: type[M], **values: Any) -> M:
    """``model.model_construct(**values)`` (no validation: for values valid by construction)
    without its per-field Python, half the time for an ``Observation``. The fields not
    given take their defaults; a required field not given is an error (TypeError), and a model
    with private attributes, which ``model_construct`` would set up, is refused."""
    found = _TEMPLATES.get(model)
    if found is None:
        if model.__private_attributes__:
            raise TypeError(f"{model.__name__} has private attributes: use model_construct")
        fields = model.model_fields
        factories: dict[str, Callable[[], Any]] = {
            n: f.default_factory  # type: ignore[misc]
            for n, f in fields.items()
            if f.default_factory is not None
        }
        template = {
            n: _REQUIRED if f.is_required() or n in factories else f.default
            for n, f in fields.items()
        }
        found = _TEMPLATES[model] = (template, factories)
    template, factories = found
    full = template.copy()
    full.update(values)  # keeps the model's field order: every key is already there
    if len(full) != len(template):
        raise TypeError(f"{model.__name__} has no field {sorted(set(full) - set(template))}")
    for name, factory in factories.items():
        if name not in values:
            full[name] = factory()
    if len(values) < len(template) and any(v is _REQUIRED for v in full.values()):
        missing = [n for n, v in full.items() if v is _REQUIRED]
        raise TypeError(f"{model.__name__}: required {missing} not given")
    return _assembled(model, full, set(values))


def _check_plain(model: type[BaseModel]) -> None:
    """Only models whose validation is their fields' types and bounds can skip pydantic."""
    deco = model.__pydantic_decorators__
    if any((deco.validators, deco.field_validators, deco.model_validators, deco.root_validators)):
        raise TypeError(f"{model.__name__} has validators: decode it with codec.decode")
    if model.model_config.get("extra") != "ignore" or model.__pydantic_post_init__ is not None:
        raise TypeError(f"{model.__name__}: unsupported model configuration")
    for info in model.model_fields.values():
        ann = info.annotation
        for sub in (ann, *get_args(ann)):
            if isinstance(sub, type) and issubclass(sub, BaseModel):
                _check_plain(sub)


_DECODERS: dict[type[BaseModel], Callable[[bytes | bytearray | memoryview], BaseModel]] = {}
_CHECKERS: dict[type[BaseModel], msgspec.msgpack.Decoder[Any]] = {}


def register(*models: type[BaseModel]) -> None:
    """Give ``models`` the compiled path (TypeError for a model it cannot mirror exactly)."""
    for model in models:
        _check_plain(model)
        plan = _Plan(model)
        dec = msgspec.msgpack.Decoder(plan.struct)
        _CHECKERS[model] = dec

        def decode_one(
            data: bytes | bytearray | memoryview,
            dec: msgspec.msgpack.Decoder[Any] = dec,
            plan: _Plan = plan,
        ) -> BaseModel:
            return plan.build(dec.decode(data))

        _DECODERS[model] = decode_one


def try_decode(data: bytes | bytearray | memoryview, expect: typing.Iterable[type[M]]) -> M | None:
    """The message if one of ``expect`` with the compiled path takes these bytes; else None
    (then ``codec.decode`` decides, with its own error if it refuses them)."""
    if not ENABLED:
        return None
    for model in expect:
        dec = _DECODERS.get(model)
        if dec is None:
            continue
        try:
            return dec(data)  # type: ignore[return-value]
        except (msgspec.DecodeError, msgspec.ValidationError, TypeError):
            continue
    return None


def try_check(data: bytes, model: type[BaseModel]) -> Any | None:
    """The validated Struct (the model's fields as attributes, no pydantic message built) if the
    compiled path of ``model`` takes these bytes; else None, and ``codec.decode`` decides. For a
    reader that keeps the bytes and needs a field or two of them (the tracker's truth frames):
    the same acceptance as ``try_decode``, without assembling the message."""
    if not ENABLED:
        return None
    dec = _CHECKERS.get(model)
    if dec is None:
        return None
    try:
        return dec.decode(data)
    except (msgspec.DecodeError, msgspec.ValidationError, TypeError):
        return None


# -- the compiled encoder ---------------------------------------------------------------------
# A sender that has a cycle's values (the world: its sensing and its truth) can skip the pydantic
# models altogether: build the message as Structs whose msgpack is ``codec.encode``'s bytes, and
# encode them in one compiled call. Building the models with ``model_construct`` and dumping them
# cost about 50 us of the world's cycle for 4 robots and 3.3 ms for 256 (bench/codec_paths.py);
# the bytes are the same (tests/unit/protocol/test_protocol_fast.py compares them on random and
# golden messages). Nothing is validated on the way, as with ``model_construct``: the sender's
# values are bounded by construction.

_WIRE: dict[tuple[type[BaseModel], bool], type[msgspec.Struct]] = {}


def _as_msgpack_does(obj: Any) -> Any:
    """What msgspec does not encode but msgpack does, the same way: a float subclass (numpy's
    float64) as its float. Anything else stays refused, as msgpack refuses it."""
    if isinstance(obj, float):
        return float(obj)
    raise TypeError(f"cannot encode {type(obj).__name__}")


_ENCODER = msgspec.msgpack.Encoder(enc_hook=_as_msgpack_does)


def wire(model: type[BaseModel], *, nested: bool = False) -> type[msgspec.Struct]:
    """The Struct that encodes as ``model`` does on the wire: its fields as keywords, those with a
    default (``kind`` and ``v`` among them) optional, in the order of ``codec.to_wire`` (``kind``
    and ``v`` first in a message, the model's order in a ``nested`` one, as ``model_dump`` gives
    it). Nested values must be the nested models' wire Structs."""
    key = (model, nested)
    found = _WIRE.get(key)
    if found is not None:
        return found
    deco = model.__pydantic_decorators__
    if deco.field_serializers or deco.model_serializers or deco.computed_fields:
        raise TypeError(f"{model.__name__} dumps itself its own way: encode it with codec.encode")
    names = list(model.model_fields)
    if any(model.model_fields[n].exclude for n in names):
        raise TypeError(f"{model.__name__} excludes a field: encode it with codec.encode")
    if not nested:
        head = [n for n in ("kind", "v") if n in names]
        names = head + [n for n in names if n not in head]
    fields: list[tuple[str, Any] | tuple[str, Any, Any]] = []
    for name in names:
        info = model.model_fields[name]
        if info.alias not in (None, name):
            raise TypeError(f"{model.__name__}.{name}: aliases are not supported")
        if info.default_factory is not None:
            factory: Any = info.default_factory
            fields.append((name, Any, msgspec.field(default_factory=factory)))
        elif info.is_required():
            fields.append((name, Any))
        else:
            fields.append((name, Any, info.default))
    struct = msgspec.defstruct(
        f"Wire{model.__name__}{'Nested' if nested else ''}", fields, kw_only=True, gc=False
    )
    _WIRE[key] = struct
    return struct


def encode_wire(message: msgspec.Struct) -> bytes:
    """The msgpack bytes of a ``wire`` Struct (``codec.encode_wire`` adds the size limit)."""
    return _ENCODER.encode(message)
