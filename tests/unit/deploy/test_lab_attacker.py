"""The malicious robot's huge-order writes (deploy/lab/attacker.py) are ones no database may
admit: the fault campaign counts a replica acknowledging one as a failure, so each must be
refused by the store's window check (services/vt_store/admission.py), whatever the clock."""

from __future__ import annotations

import pytest

from deploy.lab.attacker import FAR_K, HUGE_ORDER, freeze_writes
from protocol import ErrorCode, ProtocolError
from services.vt_store.admission import MAX_LEAD_CYCLES, Limits, check_window
from services.vt_store.wire import write_records


def test_freeze_writes_are_the_attacks_they_say() -> None:
    low, far = freeze_writes("db", 1)
    assert max(i.order for i in low.inserts) == HUGE_ORDER
    assert low.k == 0
    assert far.k == FAR_K > MAX_LEAD_CYCLES  # past a fresh clock, and half an epoch into epoch 9
    assert (low.seq, far.seq) == (1, 2)


@pytest.mark.parametrize("which", [0, 1])
def test_each_freeze_write_is_refused_out_of_window(which: int) -> None:
    w = freeze_writes("db", 1)[which]
    inserts, slots = write_records(w)
    with pytest.raises(ProtocolError) as err:
        check_window(None, "db", w.k, inserts, slots, Limits())
    assert err.value.code == ErrorCode.OUT_OF_WINDOW
