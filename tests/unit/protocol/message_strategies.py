"""Hypothesis strategies for every message model, derived from the models' own field constraints.

Reads each field's annotation and pydantic metadata (ge/gt/le/lt, max_length, pattern, Literal,
Optional, nested models, lists, dicts), so a new field or kind is covered without edits here.
"""

from __future__ import annotations

import types
import typing
from typing import Annotated, Any, Literal, Union

import annotated_types as at
from hypothesis import strategies as st
from pydantic import BaseModel
from pydantic.fields import FieldInfo

# Lists are bounded by their max_length (up to 256); keep examples small and fast.
MAX_ITEMS = 4


def _constraints(metadata: list[Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for m in metadata:
        if isinstance(m, FieldInfo):
            out.update(_constraints(list(m.metadata)))
        elif isinstance(m, at.Ge):
            out["ge"] = m.ge
        elif isinstance(m, at.Gt):
            out["gt"] = m.gt
        elif isinstance(m, at.Le):
            out["le"] = m.le
        elif isinstance(m, at.Lt):
            out["lt"] = m.lt
        elif isinstance(m, at.MaxLen):
            out["max_length"] = m.max_length
        elif isinstance(m, at.MinLen):
            out["min_length"] = m.min_length
        elif getattr(m, "pattern", None) is not None:
            out["pattern"] = m.pattern
    return out


def for_type(tp: Any, metadata: list[Any] | None = None) -> st.SearchStrategy[Any]:
    c = _constraints(metadata or [])
    origin = typing.get_origin(tp)
    if origin is Annotated:
        base, *extra = typing.get_args(tp)
        return for_type(base, [*(metadata or []), *extra])
    if isinstance(tp, type) and issubclass(tp, BaseModel):
        return for_model(tp)
    if origin is Literal:
        return st.sampled_from(typing.get_args(tp))
    if origin in (Union, types.UnionType):
        return st.one_of(*(for_type(a, metadata) for a in typing.get_args(tp)))
    if tp is type(None):
        return st.none()
    if origin is list:
        (item,) = typing.get_args(tp)
        return st.lists(
            for_type(item),
            min_size=c.get("min_length", 0),
            max_size=min(c.get("max_length", MAX_ITEMS), MAX_ITEMS),
        )
    if origin is dict:
        key, value = typing.get_args(tp)
        return st.dictionaries(
            for_type(key), for_type(value), max_size=min(c.get("max_length", MAX_ITEMS), MAX_ITEMS)
        )
    if tp is bool:
        return st.booleans()
    if tp is int:
        lo = c.get("ge", c["gt"] + 1 if "gt" in c else -(2**63))
        hi = c.get("le", c["lt"] - 1 if "lt" in c else 2**63 - 1)
        return st.integers(lo, hi)
    if tp is float:
        return st.floats(
            min_value=c.get("ge", c.get("gt", -1e12)),
            max_value=c.get("le", c.get("lt", 1e12)),
            exclude_min="gt" in c,
            exclude_max="lt" in c,
            allow_nan=False,
            allow_infinity=False,
        )
    if tp is str:
        if "pattern" in c:
            return st.from_regex(c["pattern"], fullmatch=True)
        return st.text(max_size=min(c.get("max_length", 64), 64))
    if tp is bytes:
        return st.binary(max_size=64)
    raise NotImplementedError(
        f"no strategy for {tp!r}; extend tests/unit/protocol/message_strategies.py"
    )


@st.composite
def _plume_frames(draw: st.DrawFn) -> Any:
    """PlumeFrame: its grids' lengths must match their shapes (a cross-field rule)."""
    from protocol.scene import PlumeFrame

    nx, ny = draw(st.integers(1, 8)), draw(st.integers(1, 8))
    wnx, wny = draw(st.integers(1, 4)), draw(st.integers(1, 4))
    floor = draw(st.floats(1e-6, 1.0))
    wind = st.lists(st.floats(-20.0, 20.0), min_size=wnx * wny, max_size=wnx * wny)
    fields = {
        name: for_type(info.annotation, list(info.metadata))
        for name, info in PlumeFrame.model_fields.items()
        if name
        not in (
            "kind",
            "v",
            "nx",
            "ny",
            "levels",
            "wind_nx",
            "wind_ny",
            "wind_u",
            "wind_v",
            "c_floor_ppm",
            "c_max_ppm",
        )
    }
    return draw(
        st.builds(
            PlumeFrame,
            nx=st.just(nx),
            ny=st.just(ny),
            levels=st.binary(min_size=nx * ny, max_size=nx * ny),
            wind_nx=st.just(wnx),
            wind_ny=st.just(wny),
            wind_u=wind,
            wind_v=wind,
            c_floor_ppm=st.just(floor),
            c_max_ppm=st.floats(floor * 2, 1e12),
            **fields,
        )
    )


def for_model(model: type[BaseModel]) -> st.SearchStrategy[Any]:
    if "kind" in model.model_fields and model.model_fields["kind"].default == "plume":
        return _plume_frames()
    fields = {
        name: for_type(info.annotation, list(info.metadata))
        for name, info in model.model_fields.items()
        if name not in ("kind", "v")
    }
    return st.builds(model, **fields)
