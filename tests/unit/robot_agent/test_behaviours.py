"""T_L bookkeeping of design §3.3."""

from services.robot_agent.behaviours import Transition, advance

LAM = 18


def drive(detections: list[bool], behaviour="wait", t_l=0) -> list[Transition]:
    out = []
    for det in detections:
        tr = advance(behaviour, t_l, det, at_source=False, at_end=False, lambda_cycles=LAM)
        behaviour, t_l = tr.new, tr.t_l
        out.append(tr)
    return out


def test_wait_until_first_detection_then_track_in_and_out_at_t_l_3() -> None:
    trs = drive([False, False, True, False, False, False, False, False, True])
    assert [t.new for t in trs] == ["wait", "wait", "track_in", "track_in", "track_in"] + [
        "track_out"
    ] * 3 + ["track_in"]
    assert [t.t_l for t in trs] == [0, 0, 0, 1, 2, 3, 4, 5, 0]
    assert trs[5].start_trackout
    assert trs[8].end_trackout == "success"
    assert trs[8].t_l_reached == 6  # six cycles since the last detection


def test_two_non_detections_do_not_lose_contact() -> None:
    trs = drive([True, False, False, True, False, False, True])
    assert all(t.new == "track_in" for t in trs)
    assert not any(t.start_trackout for t in trs)


def test_quickest_success_has_t_l_4() -> None:
    trs = drive([True, False, False, False, True])
    assert trs[-1].end_trackout == "success"
    assert trs[-1].t_l_reached == 4


def test_failure_when_t_l_passes_lambda_then_casting() -> None:
    trs = drive([True] + [False] * (LAM + 1) + [False, True])
    assert trs[LAM].new == "track_out"  # T_L = lambda is still Track-Out
    assert trs[LAM].t_l == LAM
    fail = trs[LAM + 1]
    assert (fail.new, fail.end_trackout, fail.t_l_reached, fail.start_casting) == (
        "reacquire",
        "failure",
        LAM + 1,
        True,
    )
    assert trs[-2].new == "reacquire"
    assert trs[-1].new == "track_in"
    assert trs[-1].end_trackout is None


def test_success_at_lambda() -> None:
    trs = drive([True] + [False] * (LAM - 1) + [True])
    assert trs[-1].end_trackout == "success"
    assert trs[-1].t_l_reached == LAM


def test_home_cuts_a_track_out_and_parks() -> None:
    tr = advance("track_out", 5, False, at_source=True, at_end=False, lambda_cycles=LAM)
    assert (tr.new, tr.end_trackout) == ("home", "cut")
    assert advance("track_in", 1, True, True, False, LAM).end_trackout is None
    assert advance("home", 1, False, False, False, LAM).new == "home"
    assert advance("home", 1, False, False, True, LAM).new == "done"
    assert advance("wait", 0, False, True, False, LAM).new == "wait"


def test_a_detection_on_reaching_the_source_ends_the_track_out_as_a_success() -> None:
    # Otherwise methods that reach the source mid-Track-Out (BUS heads nearly upwind) would lose
    # their re-contacts from sr's numerator and denominator alike.
    tr = advance("track_out", 5, True, at_source=True, at_end=False, lambda_cycles=LAM)
    assert (tr.new, tr.end_trackout, tr.t_l_reached) == ("home", "success", 6)
    late = advance("track_out", LAM, True, at_source=True, at_end=False, lambda_cycles=LAM)
    assert (late.end_trackout, late.t_l_reached) == ("failure", LAM + 1)


def test_paper_literal_a_detection_at_lambda_is_a_failure_one_before_a_success() -> None:
    """design §6.1: with ``strict`` a re-contact counts only while T_L < lambda."""

    def run(gap: int) -> Transition:
        behaviour, t_l = "wait", 0
        tr = Transition("wait", 0)
        for det in [True] + [False] * gap + [True]:
            tr = advance(behaviour, t_l, det, False, False, LAM, strict=True)
            behaviour, t_l = tr.new, tr.t_l
        return tr

    at_lambda, before = run(LAM - 1), run(LAM - 2)
    assert (at_lambda.end_trackout, at_lambda.t_l_reached, at_lambda.new) == (
        "failure",
        LAM,
        "track_in",
    )
    assert (before.end_trackout, before.t_l_reached) == ("success", LAM - 1)
