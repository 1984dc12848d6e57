"""Shared pieces of every wire message: the frozen base model, the version, bounded number types.

Every message is a frozen pydantic model with a ``kind`` literal (its tag in the channel's
discriminated union) and ``v``, the protocol version. NaN and infinities are refused everywhere;
positions must lie in the arena (with a small margin for noisy camera poses).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field

PROTOCOL_VERSION: Literal[1] = 1

# The lab's valid region (design §4): 7 m along x, 5 m along y, origin at a corner.
ARENA_X_M = 7.0
ARENA_Y_M = 5.0
# Camera noise and disc radii put honest readings slightly outside the walls.
ARENA_MARGIN_M = 0.5

X = Annotated[float, Field(ge=-ARENA_MARGIN_M, le=ARENA_X_M + ARENA_MARGIN_M)]
Y = Annotated[float, Field(ge=-ARENA_MARGIN_M, le=ARENA_Y_M + ARENA_MARGIN_M)]
Angle = Annotated[float, Field(ge=-4 * math.pi, le=4 * math.pi)]
Finite = Annotated[float, Field(ge=-1e12, le=1e12)]
NonNeg = Annotated[float, Field(ge=0.0, le=1e12)]
CYCLE_MAX = 10_000_000  # the largest cycle the wire carries (a sequence's epochs live below it)
Cycle = Annotated[int, Field(ge=0, le=CYCLE_MAX)]
RobotId = Annotated[int, Field(ge=0, le=4095)]
Name = Annotated[str, Field(pattern=r"^[A-Za-z0-9_-]{1,64}$")]
Text = Annotated[str, Field(max_length=4096)]
# Wind speeds in the lab stay under a few m/s; 20 m/s bounds any plausible reading.
WindComponent = Annotated[float, Field(ge=-20.0, le=20.0)]


class Message(BaseModel):
    """Base of every wire message."""

    model_config = ConfigDict(frozen=True, extra="ignore", allow_inf_nan=False, strict=False)

    v: Literal[1] = PROTOCOL_VERSION


class Point(BaseModel):
    """A position in the arena, metres."""

    model_config = ConfigDict(frozen=True, extra="ignore", allow_inf_nan=False)

    x: X
    y: Y
