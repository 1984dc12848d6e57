"""Foxglove's message schemas in their JSON encoding, as far as the export uses them.

Foxglove recognises a channel by its schema *name* (``foxglove.SceneUpdate``,
``foxglove.PoseInFrame``, ``foxglove.Grid``) with schema encoding ``jsonschema`` and message
encoding ``json``; the JSON Schema text travels in the file so that any reader can check a
message. The schemas below are written here from Foxglove's published field lists and cover
the fields this export writes (timestamps as ``{sec, nsec}``, bytes as base64 strings, enums as
their integer values). The builders return plain dicts in those shapes.
"""

from __future__ import annotations

import base64
import math
from typing import Any

_NUM: dict[str, Any] = {"type": "number"}
_INT: dict[str, Any] = {"type": "integer", "minimum": 0}


def _obj(title: str, props: dict[str, Any]) -> dict[str, Any]:
    return {"title": title, "type": "object", "properties": props, "required": list(props)}


def _arr(item: dict[str, Any]) -> dict[str, Any]:
    return {"type": "array", "items": item}


_TIME = _obj(
    "time", {"sec": _INT, "nsec": {"type": "integer", "minimum": 0, "maximum": 999_999_999}}
)
_DURATION = _obj("duration", {"sec": {"type": "integer"}, "nsec": _INT})
_VEC3 = _obj("foxglove.Vector3", {"x": _NUM, "y": _NUM, "z": _NUM})
_POINT3 = _obj("foxglove.Point3", {"x": _NUM, "y": _NUM, "z": _NUM})
_QUAT = _obj("foxglove.Quaternion", {"x": _NUM, "y": _NUM, "z": _NUM, "w": _NUM})
_POSE = _obj("foxglove.Pose", {"position": _VEC3, "orientation": _QUAT})
_COLOR = _obj("foxglove.Color", {"r": _NUM, "g": _NUM, "b": _NUM, "a": _NUM})
_KV = _obj("foxglove.KeyValuePair", {"key": {"type": "string"}, "value": {"type": "string"}})

_ARROW = _obj(
    "foxglove.ArrowPrimitive",
    {
        "pose": _POSE,
        "shaft_length": _NUM,
        "shaft_diameter": _NUM,
        "head_length": _NUM,
        "head_diameter": _NUM,
        "color": _COLOR,
    },
)
_SPHERE = _obj("foxglove.SpherePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_CUBE = _obj("foxglove.CubePrimitive", {"pose": _POSE, "size": _VEC3, "color": _COLOR})
_CYLINDER = _obj(
    "foxglove.CylinderPrimitive",
    {"pose": _POSE, "size": _VEC3, "bottom_scale": _NUM, "top_scale": _NUM, "color": _COLOR},
)
_LINE = _obj(
    "foxglove.LinePrimitive",
    {
        "type": {
            "title": "foxglove.LineType",
            "description": "0 LINE_STRIP, 1 LINE_LOOP, 2 LINE_LIST",
            "enum": [0, 1, 2],
        },
        "pose": _POSE,
        "thickness": _NUM,
        "scale_invariant": {"type": "boolean"},
        "points": _arr(_POINT3),
        "color": _COLOR,
        "colors": _arr(_COLOR),
        "indices": _arr(_INT),
    },
)
_TEXT = _obj(
    "foxglove.TextPrimitive",
    {
        "pose": _POSE,
        "billboard": {"type": "boolean"},
        "font_size": _NUM,
        "scale_invariant": {"type": "boolean"},
        "color": _COLOR,
        "text": {"type": "string"},
    },
)
_ENTITY = _obj(
    "foxglove.SceneEntity",
    {
        "timestamp": _TIME,
        "frame_id": {"type": "string"},
        "id": {"type": "string"},
        "lifetime": _DURATION,
        "frame_locked": {"type": "boolean"},
        "metadata": _arr(_KV),
        "arrows": _arr(_ARROW),
        "cubes": _arr(_CUBE),
        "spheres": _arr(_SPHERE),
        "cylinders": _arr(_CYLINDER),
        "lines": _arr(_LINE),
        "triangles": _arr({"type": "object"}),
        "texts": _arr(_TEXT),
        "models": _arr({"type": "object"}),
    },
)
_DELETION = _obj(
    "foxglove.SceneEntityDeletion",
    {
        "timestamp": _TIME,
        "type": {
            "title": "foxglove.SceneEntityDeletionType",
            "description": "0 MATCHING_ID, 1 ALL",
            "enum": [0, 1],
        },
        "id": {"type": "string"},
    },
)

SCENE_UPDATE = {
    **_obj("foxglove.SceneUpdate", {"deletions": _arr(_DELETION), "entities": _arr(_ENTITY)}),
    "description": "An update to the entities of a 3D scene",
}
POSE_IN_FRAME = {
    **_obj(
        "foxglove.PoseInFrame", {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE}
    ),
    "description": "A timestamped pose in a named frame",
}
_FIELD = _obj(
    "foxglove.PackedElementField",
    {
        "name": {"type": "string"},
        "offset": _INT,
        "type": {
            "title": "foxglove.NumericType",
            "enum": [0, 1, 2, 3, 4, 5, 6, 7, 8],
            "description": "1 UINT8, 2 INT8, 3 UINT16, 4 INT16, 5 UINT32, 6 INT32, 7 FLOAT32, 8 FLOAT64",
        },
    },
)
GRID = {
    **_obj(
        "foxglove.Grid",
        {
            "timestamp": _TIME,
            "frame_id": {"type": "string"},
            "pose": _POSE,
            "column_count": _INT,
            "cell_size": _obj("foxglove.Vector2", {"x": _NUM, "y": _NUM}),
            "row_stride": _INT,
            "cell_stride": _INT,
            "fields": _arr(_FIELD),
            "data": {"type": "string", "contentEncoding": "base64"},
        },
    ),
    "description": "A 2D grid of data",
}

SCHEMAS = {s["title"]: s for s in (SCENE_UPDATE, POSE_IN_FRAME, GRID)}
UINT8 = 1
FRAME = "lab"  # every pose is in the lab's frame: metres, origin at a corner, z up


# -- builders --------------------------------------------------------------------------------
def stamp(t_s: float) -> dict[str, int]:
    sec = math.floor(t_s)
    return {"sec": int(sec), "nsec": min(999_999_999, round((t_s - sec) * 1e9))}


def pose(x: float, y: float, yaw_rad: float = 0.0, z: float = 0.0) -> dict[str, Any]:
    """A pose in the plane: a rotation of ``yaw_rad`` about z."""
    return {
        "position": {"x": x, "y": y, "z": z},
        "orientation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw_rad / 2), "w": math.cos(yaw_rad / 2)},
    }


def color(hex_rgb: str, a: float = 1.0) -> dict[str, float]:
    h = hex_rgb.lstrip("#")
    r, g, b = (int(h[i : i + 2], 16) / 255.0 for i in (0, 2, 4))
    return {"r": r, "g": g, "b": b, "a": a}


def entity(t_s: float, ident: str, **primitives: list[dict[str, Any]]) -> dict[str, Any]:
    out: dict[str, Any] = {
        "timestamp": stamp(t_s),
        "frame_id": FRAME,
        "id": ident,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
    }
    for name in (
        "arrows",
        "cubes",
        "spheres",
        "cylinders",
        "lines",
        "triangles",
        "texts",
        "models",
    ):
        out[name] = primitives.get(name, [])
    return out


def line(
    points: list[tuple[float, float]], rgb: str, thickness_m: float = 0.02, a: float = 1.0
) -> dict[str, Any]:
    return {
        "type": 0,
        "pose": pose(0.0, 0.0),
        "thickness": thickness_m,
        "scale_invariant": False,
        "points": [{"x": x, "y": y, "z": 0.0} for x, y in points],
        "color": color(rgb, a),
        "colors": [],
        "indices": [],
    }


def arrow(x: float, y: float, yaw: float, length_m: float, rgb: str) -> dict[str, Any]:
    return {
        "pose": pose(x, y, yaw, 0.05),
        "shaft_length": length_m * 0.7,
        "shaft_diameter": 0.03,
        "head_length": length_m * 0.3,
        "head_diameter": 0.08,
        "color": color(rgb),
    }


def sphere(x: float, y: float, d_m: float, rgb: str, a: float = 1.0) -> dict[str, Any]:
    return {"pose": pose(x, y), "size": {"x": d_m, "y": d_m, "z": d_m}, "color": color(rgb, a)}


def cube(x: float, y: float, d_m: float, rgb: str, a: float = 1.0) -> dict[str, Any]:
    return {"pose": pose(x, y), "size": {"x": d_m, "y": d_m, "z": 0.02}, "color": color(rgb, a)}


def cylinder(x: float, y: float, d_m: float, h_m: float, rgb: str) -> dict[str, Any]:
    return {
        "pose": pose(x, y, 0.0, h_m / 2),
        "size": {"x": d_m, "y": d_m, "z": h_m},
        "bottom_scale": 1.0,
        "top_scale": 1.0,
        "color": color(rgb),
    }


def text(x: float, y: float, words: str, rgb: str = "#222222") -> dict[str, Any]:
    return {
        "pose": pose(x, y, 0.0, 0.3),
        "billboard": True,
        "font_size": 14.0,
        "scale_invariant": True,
        "color": color(rgb),
        "text": words,
    }


def grid(
    t_s: float, x0: float, y0: float, cell_m: float, nx: int, levels: bytes, name: str
) -> dict[str, Any]:
    """A one-byte-per-cell grid of ``nx`` columns whose corner is at (x0, y0), rows along y
    (Foxglove's row-major order; the row count is ``len(levels) / nx``)."""
    return {
        "timestamp": stamp(t_s),
        "frame_id": FRAME,
        "pose": pose(x0, y0),
        "column_count": nx,
        "cell_size": {"x": cell_m, "y": cell_m},
        "row_stride": nx,
        "cell_stride": 1,
        "fields": [{"name": name, "offset": 0, "type": UINT8}],
        "data": base64.b64encode(levels).decode("ascii"),
    }
