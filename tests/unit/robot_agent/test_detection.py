"""Eq. 8 with the detection margin (design §3.1)."""

import numpy as np

from services.robot_agent.detection import Detector


def run(series: list[float], margin: float, delta: float = 0.5) -> list[bool]:
    d = Detector(delta, margin)
    return [d.update(c) for c in series]


def test_given_series_literal_eq8() -> None:
    # cbar: 10, 10, 12, 12, 11.5, 11.25
    assert run([10, 10, 14, 12, 11, 11], margin=0.0) == [False, False, True, False, False, False]


def test_threshold_values() -> None:
    d = Detector(0.5, 0.0)
    for c in [10, 10, 14, 12, 11]:
        d.update(c)
    assert d.cbar == 11.5


def test_margin_needs_a_real_rise() -> None:
    assert run([10, 10, 14, 12, 11], margin=4.0) == [False, False, False, False, False]
    assert run([10, 10, 15, 12, 11], margin=4.0) == [False, False, True, False, False]


def test_quantised_flicker_fires_for_as_long_as_cbar_creeps_up() -> None:
    # design §3.1: after one downward flicker of a quantised reading, m = 0 fires again and again.
    series = [100.0, 99.0, 100.0, 100.0, 100.0, 100.0]
    assert run(series, margin=0.0) == [False, False, True, True, True, True]
    assert not any(run(series, margin=4.0))


def test_clean_air_false_detections_under_one_percent_at_default_margin() -> None:
    # The world's reading: 10-bit ADC counts, clean-air white noise sigma 1.0 count.
    rng = np.random.default_rng(7)
    series = np.clip(np.rint(120.0 + rng.normal(0.0, 1.0, 20_000)), 0, 1023).tolist()
    rate_default = sum(run(series, margin=4.0)) / len(series)
    rate_literal = sum(run(series, margin=0.0)) / len(series)
    assert rate_default < 0.01
    assert rate_literal > 0.3  # the literal rule fires on a large share of clean-air cycles
