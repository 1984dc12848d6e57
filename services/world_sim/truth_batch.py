"""When a run's truth frames go out: one at a time while they are rare, in batches while they
are not (protocol/batch.py's ``TruthBatch``; docs/contracts.md, "Truth in batches").

A lock-step run steps every 2-3 ms, and each ``TruthFrame`` published alone costs its sender a
publication, the router a forwarding and every watcher (the tracker, a viewer, the ROS 2
gateway) a wake-up: a sixth of a bus cycle's CPU for messages no robot waits for
(docs/performance.md section 8.3). Watchers need the frames in order and all of them, not each
within a millisecond. The rule, pure (the shell in run.py keeps the clock and the timer):

- a frame is sent at once when the previous send is ``max_wait_s`` old or more: a real-time
  run's frames (one a cycle of 0.5 s) and a lock-step run's first frame go alone, unchanged;
- otherwise it is held, and the held frames go together once ``max_frames`` or ``max_bytes``
  are held or the oldest has waited ``max_wait_s`` (the shell's timer sends them if no frame
  comes to trigger it);
- ``take()`` hands over whatever is held: before a ``RobotDropped`` on the same key and at the
  run's end, so that no frame is overtaken and none outlives its run.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

# A batch's frames go 25 ms late at most: a viewer drawing at 30 frames a second sees no lag.
MAX_WAIT_S = 0.025
MAX_FRAMES = 16
MAX_BYTES = 256 * 1024  # a 1,024-robot frame is about 60 kB: a few of them per batch


@dataclass
class TruthBatcher:
    """The frames of one run held for their batch (each as its encoded bytes)."""

    max_frames: int = MAX_FRAMES
    max_bytes: int = MAX_BYTES
    max_wait_s: float = MAX_WAIT_S
    _held: list[bytes] = field(default_factory=list)
    _held_bytes: int = 0
    _first_s: float = 0.0  # when the oldest held frame came
    _sent_s: float = -math.inf  # when frames last went out

    def __post_init__(self) -> None:
        if self.max_frames < 1 or self.max_bytes < 1 or self.max_wait_s < 0:
            raise ValueError(
                f"a batch needs max_frames >= 1, max_bytes >= 1 and max_wait_s >= 0, got "
                f"{self.max_frames}, {self.max_bytes} and {self.max_wait_s}"
            )

    def add(self, frame: bytes, now_s: float) -> list[bytes]:
        """Hold ``frame`` (taken at ``now_s``); the frames to send now, oldest first (often none)."""
        if not self._held:
            self._first_s = now_s
        self._held.append(frame)
        self._held_bytes += len(frame)
        if (
            now_s - self._sent_s >= self.max_wait_s
            or now_s - self._first_s >= self.max_wait_s
            or len(self._held) >= self.max_frames
            or self._held_bytes >= self.max_bytes
        ):
            return self.take(now_s)
        return []

    def due_s(self) -> float | None:
        """When the held frames must go if no other frame comes (None: nothing held)."""
        return self._first_s + self.max_wait_s if self._held else None

    def take(self, now_s: float) -> list[bytes]:
        """Every held frame, oldest first; nothing is held afterwards."""
        out, self._held, self._held_bytes = self._held, [], 0
        if out:
            self._sent_s = now_s
        return out

    def __len__(self) -> int:
        return len(self._held)
