"""``Misuse``: a pure core called out of order by its own shell, which is a bug on our side.

The cores (the VT store's quorum, batcher and catch-up plan, the robot agent, the world) take
two kinds of input and treat them differently. What comes from the network may be late,
duplicated or reordered (an acknowledgement after the verdict, a peer's listing nobody asked
for, a re-sent observation): that is normal, and a core takes it as a silent no-op. A call the
core's own shell makes in the wrong order (``start()`` twice, a step after the run is over, the
same write submitted twice) cannot come from the network; going on would hide the bug, so the
core raises ``Misuse`` at once, naming the call and the state it found.
"""

from __future__ import annotations


class Misuse(RuntimeError):
    """A pure core was called out of order by its own shell (not by anything on the wire)."""
