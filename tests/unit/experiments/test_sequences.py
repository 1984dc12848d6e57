"""Fleet-memory sequences: planning, learning curves, differences over sequences, Holm, and the
held-out family rendered from a summary (services/experiments/sequences.py, study/learning.py)."""

from __future__ import annotations

from typing import Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from protocol.messages import RunRequest
from services.experiments import campaign as camp
from services.experiments.overrides import Overrides
from services.experiments.sequences import (
    Table,
    holm,
    memory_name,
    paired_over_sequences,
    rise,
    sr_by_index,
    table_from_rows,
    table_rows,
    units,
)
from services.experiments.study import learning


def _table(rates: list[float], n_seq: int = 8, total: int = 40) -> Table:
    """n_seq sequences whose run i re-contacts rates[i] of ``total`` Track-Outs (one noisy)."""
    return {
        9000 + 10 * k: {i: (round(total * r) - (k % 2), total) for i, r in enumerate(rates)}
        for k in range(n_seq)
    }


def test_a_campaign_with_sequences_plans_consecutive_seeds_per_memory() -> None:
    cells = [camp.Cell("M", "cvtf-ctx"), camp.Cell("M", "stay")]
    planned = camp.plan("c1", cells, 6, 9000, Overrides(), sequence=3)
    reqs = [p.request for p in planned if p.cell.method == "cvtf-ctx"]
    assert [r.seed for r in reqs] == list(range(9000, 9006))
    assert [r.memory_index for r in reqs] == [0, 1, 2, 0, 1, 2]
    assert len({r.memory for r in reqs}) == 2
    assert {r.memory for r in reqs}.isdisjoint({p.request.memory for p in planned[1::2]})
    # units: whole sequences in order, every cell's first sequence before any second one
    us = units([p.request for p in planned])
    assert [len(u) for u in us] == [3, 3, 3, 3]
    assert [u[0].memory_index for u in us] == [0, 0, 0, 0]
    assert us[0][0].seed == us[1][0].seed == 9000
    plain = camp.plan("c1", cells, 2, 9000, Overrides())
    assert all(p.request.memory is None for p in plain)
    assert units([p.request for p in plain]) == [[p.request] for p in plain]


def test_memory_names_are_key_chunks_and_distinct() -> None:
    long = "x" * 80
    a, b = memory_name(long, 0), memory_name(long + "y", 0)
    assert a != b
    for name in (a, b, memory_name("short", 7)):
        RunRequest(run="r", field="M", method="stay", memory=name)  # a valid Name


def test_sr_by_index_pools_sequences_and_a_flat_control_stays_flat() -> None:
    flat = _table([0.5] * 10)
    curve = sr_by_index(flat, seed=1, salt=0)
    assert [p["index"] for p in curve] == list(range(10))
    assert all(p["sequences"] == 8 for p in curve)
    assert len({p["sr"] for p in curve}) == 1
    lo, hi = curve[0]["sr_ci95"]
    assert lo <= curve[0]["sr"] <= hi
    assert table_from_rows(table_rows(flat)) == flat


def test_a_rising_curve_rises_and_beats_a_flat_one() -> None:
    rising = _table([0.2 + 0.05 * i for i in range(10)])
    flat = _table([0.4] * 10)
    up = rise(rising, seed=1, salt=1)
    assert up["diff"] > 0.2
    assert up["ci95_lo"] > 0
    assert up["p_le_0"] < 0.01
    assert rise(flat, seed=1, salt=1)["diff"] == pytest.approx(0.0)
    assert rise(rising, flat, seed=1, salt=2)["diff"] == pytest.approx(up["diff"])


def test_paired_over_sequences_of_identical_cells_is_exactly_zero() -> None:
    t = _table([0.3 + 0.02 * i for i in range(10)])
    res = paired_over_sequences(t, t, seed=3, salt=0)
    assert (res["diff"], res["ci95_lo"], res["ci95_hi"]) == (0.0, 0.0, 0.0)
    assert res["p_le_0"] == 1.0
    better = _table([0.6] * 10)
    res = paired_over_sequences(better, t, seed=3, salt=0)
    assert res["diff"] > 0
    assert res["ci95_lo"] > 0
    assert res["sequences"] == 8


def test_holm_matches_a_worked_example() -> None:
    # p sorted: 0.01 (x4 = 0.04), 0.02 (x3 = 0.06), 0.03 (x2 = 0.06), 0.04 (x1 = 0.04 -> 0.06)
    assert holm([0.03, 0.01, 0.04, 0.02]) == pytest.approx([0.06, 0.04, 0.06, 0.06])
    assert holm([]) == []


@given(st.lists(st.floats(0.0, 1.0), min_size=1, max_size=30))
def test_holm_is_monotone_capped_and_never_below_the_raw_p(ps: list[float]) -> None:
    adj = holm(ps)
    assert all(a >= p for a, p in zip(adj, ps, strict=True))
    assert all(a <= 1.0 for a in adj)
    order = sorted(range(len(ps)), key=lambda i: ps[i])
    assert all(adj[order[i]] <= adj[order[i + 1]] for i in range(len(ps) - 1))


def _summary() -> dict[str, Any]:
    tables = {
        "cvtf-ctx": _table([0.45 + 0.02 * i for i in range(10)]),
        "vtf-ctx": _table([0.45 + 0.005 * i for i in range(10)]),
        "cvtf-ctx-frozen": _table([0.45] * 10),
        "bus": _table([0.4] * 10),
        "rbus": _table([0.45] * 10),
        "stay": _table([0.56] * 10),
    }
    cells = []
    for f in ("M", "S", "N"):
        for m, t in tables.items():
            succ = sum(s for per in t.values() for s, _ in per.values())
            tot = sum(n for per in t.values() for _, n in per.values())
            cells.append(
                {
                    "field": f,
                    "method": m,
                    "sr": succ / tot,
                    "successes": succ,
                    "trackouts": tot,
                    "greedy_share": None,
                    "sr_by_index": sr_by_index(t, seed=9000, salt=0),
                    "sequence_counts": table_rows(t),
                }
            )
    return {"config": {"seed": 9000}, "cells": cells}


def test_the_held_out_family_is_six_comparisons_per_field_with_holm() -> None:
    rows = learning.family(_summary())
    assert len(rows) == 18
    by = {(r["field"], r["b"], r["comparison"].startswith("rise")): r for r in rows}
    assert by[("M", "bus", False)]["holds"]
    assert not by[("M", "stay", False)]["holds"]  # stay (0.56) beats the learner (0.54 mean)
    assert by[("S", "cvtf-ctx-frozen", True)]["holds"]  # the learner's curve rises, frozen's not
    assert all(r["p_holm"] >= r["p_le_0"] for r in rows)
    lines = learning.verdict_table(_summary())
    assert len(lines) == 2 + 18
    assert len(learning.curves_table(_summary())) == 2 + 18
    assert len(learning.by_index_table(_summary())) == 2 + 18
