"""Every Zenoh key expression the system uses, built by functions.

No other module writes a key string. The layout is ``<root>/v1/...`` with a configurable root
(default ``cpt``) and the protocol version segment, so a breaking change gets a new segment and
two deployments on one network use two roots.

Ids are single chunks (``[A-Za-z0-9_-]``, at most 64 characters), so ``*`` always matches exactly
one id and an id can never smuggle in a ``/`` (dora-rs #2666).
"""

from __future__ import annotations

import re
from dataclasses import dataclass

from protocol.errors import ProtocolError

VERSION_SEGMENT = "v1"
DEFAULT_ROOT = "cpt"
_ID = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_ROOT = re.compile(r"^[A-Za-z0-9_-]{1,32}(/[A-Za-z0-9_-]{1,32}){0,3}$")


def check_id(value: str | int, what: str = "id") -> str:
    """Return ``value`` as a key chunk, or raise ProtocolError saying why it cannot be one."""
    text = str(value)
    if not _ID.match(text):
        raise ProtocolError(
            "bad_id",
            f"{what} {text!r} is not a valid key chunk: use 1 to 64 of A-Z a-z 0-9 _ -",
        )
    return text


@dataclass(frozen=True)
class Keys:
    """Key builder for one deployment root."""

    root: str = DEFAULT_ROOT

    def __post_init__(self) -> None:
        if not _ROOT.match(self.root):
            raise ProtocolError("bad_root", f"key root {self.root!r} must be 1 to 4 plain chunks")

    @property
    def base(self) -> str:
        return f"{self.root}/{VERSION_SEGMENT}"

    # -- membership -------------------------------------------------------------------------
    def alive(self, service: str, instance: str | int) -> str:
        """Liveliness token of one service instance."""
        return f"{self.base}/alive/{check_id(service, 'service')}/{check_id(instance, 'instance')}"

    def alive_all(self, service: str | None = None) -> str:
        return f"{self.base}/alive/{check_id(service, 'service') if service else '*'}/*"

    # -- run control (queries answered by a world simulator) ---------------------------------
    def run_start(self, run: str = "*") -> str:
        """``*``: the simulator's queryable for every run's start."""
        return f"{self.base}/run/{self._run(run)}/start"

    def run_abort(self, run: str = "*") -> str:
        return f"{self.base}/run/{self._run(run)}/abort"

    def runs_active(self, sim: str = "*") -> str:
        """Queryable of a simulator listing the runs it is running now (late-joining agents)."""
        return f"{self.base}/sim/{sim if sim == '*' else check_id(sim, 'sim')}/runs"

    # -- one run's channels -----------------------------------------------------------------
    def run_announce(self, run: str = "*") -> str:
        return f"{self.base}/run/{self._run(run)}/announce"

    def run_end(self, run: str = "*") -> str:
        return f"{self.base}/run/{self._run(run)}/end"

    def truth(self, run: str = "*") -> str:
        return f"{self.base}/run/{self._run(run)}/truth"

    def obs(self, run: str, robot: int | str) -> str:
        return f"{self.base}/run/{self._run(run)}/robot/{self._robot(robot)}/obs"

    def cmd(self, run: str, robot: int | str) -> str:
        return f"{self.base}/run/{self._run(run)}/robot/{self._robot(robot)}/cmd"

    def event(self, run: str = "*", robot: int | str = "*") -> str:
        return f"{self.base}/run/{self._run(run)}/robot/{self._robot(robot)}/event"

    # -- VT store ----------------------------------------------------------------------------
    def vt(self, db: str, *rest: str) -> str:
        """``<base>/vt/<db>/<rest...>``; ``db`` may be ``*``; the rest are plain chunks (or ``*``,
        ``**``); an argument holding ``a/b`` counts as two chunks."""
        head = f"{self.base}/vt/{db if db == '*' else check_id(db, 'database')}"
        return "/".join([head, *_chunks(rest)])

    # -- tracker -----------------------------------------------------------------------------
    def tracker(self, *rest: str) -> str:
        return "/".join([f"{self.base}/tracker", *_chunks(rest)])

    # -- diagnostics (services.runtime.echo, benchmarks, tests) ----------------------------
    def diag(self, *rest: str) -> str:
        return "/".join([f"{self.base}/diag", *_chunks(rest)])

    # -- helpers -----------------------------------------------------------------------------
    @staticmethod
    def _run(run: str) -> str:
        return run if run == "*" else check_id(run, "run")

    @staticmethod
    def _robot(robot: int | str) -> str:
        return "*" if robot == "*" else check_id(robot, "robot")

    def chunks_after_base(self, key: str) -> list[str]:
        """Split a concrete key into its chunks after ``<root>/v1`` (for routing in services)."""
        prefix = self.base + "/"
        if not key.startswith(prefix):
            raise ProtocolError("foreign_key", f"key {key!r} is not under {self.base}")
        return key[len(prefix) :].split("/")


def _chunks(parts: tuple[str, ...]) -> list[str]:
    """Validated key chunks: plain ids or the wildcards ``*`` and ``**``; never empty, ``?`` or ``$``."""
    chunks = [chunk for part in parts for chunk in str(part).split("/")]
    return [c if c in ("*", "**") else check_id(c, "key chunk") for c in chunks]


DEFAULT_KEYS = Keys()
