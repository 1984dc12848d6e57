"""The parameter table of docs/design.md §3.6 against ``AgentParams``: one row per wire name.

A field added to ``AgentParams`` without a wire name, a wire name missing from the table, or a
table row for a name that no longer exists fails here, so the table cannot drift from the code.
"""

from __future__ import annotations

import dataclasses
import re
from pathlib import Path

from services.robot_agent import params as agent_params
from services.robot_agent.params import WIRE_NAMES, AgentParams

DESIGN = Path(__file__).resolve().parents[3] / "docs" / "design.md"
# Not set by a request's params: the method is the request's own field, the run's cycle and time
# limit come with RunStarted (AgentParams.with_run).
NOT_WIRE = {"method", "cycle_s", "time_limit_s"}


def _section(text: str, anchor: str) -> str:
    start = text.index(f'<a id="{anchor}"></a>')
    end = text.index('<a id="s', start + 1)
    return text[start:end]


def table_names(text: str) -> set[str]:
    """The backticked names in the first column of the §3.6 table."""
    rows = [ln for ln in _section(text, "s3.6").splitlines() if ln.startswith("| `")]
    assert rows, "docs/design.md §3.6 has no parameter table"
    return {n for row in rows for n in re.findall(r"`([^`]+)`", row.split("|")[1])}


def test_every_agent_field_has_a_wire_name() -> None:
    wired = {field for field, _ in agent_params._WIRE.values()}
    fields = {f.name for f in dataclasses.fields(AgentParams)} - NOT_WIRE
    assert fields - wired == set(), "AgentParams fields no request can set"


def test_the_design_table_lists_every_wire_name_and_no_other() -> None:
    names = table_names(DESIGN.read_text(encoding="utf-8"))
    assert WIRE_NAMES - names == set(), "wire names missing from docs/design.md §3.6"
    assert names - WIRE_NAMES == set(), "docs/design.md §3.6 names parameters that do not exist"


def test_the_check_sees_a_missing_and_a_stale_row() -> None:
    text = DESIGN.read_text(encoding="utf-8")
    names = table_names(text)
    dropped = text.replace("| `vt_radius_m` |", "| vt_radius |", 1)
    assert names - table_names(dropped) == {"vt_radius_m"}
    stale = text.replace("| `d_big_m` |", "| `d_big_m`, `gone_m` |", 1)
    assert table_names(stale) - WIRE_NAMES == {"gone_m"}
