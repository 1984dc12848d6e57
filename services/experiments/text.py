"""How numbers read in every report and table: one ``fmt`` for values, one ``ci_text`` for the
bootstrap intervals (services/tracker/bootstrap.py), so report.md, the reproduction and the study's
tables print the same number the same way."""

from __future__ import annotations

import math
from collections.abc import Sequence

MISSING = "–"


def fmt(x: object, digits: int = 2, pct: bool = False) -> str:
    """A value with ``digits`` decimals, or a fraction in per cent; "–" for None and NaN."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return MISSING
    if isinstance(x, int | float):
        return f"{100 * x:.1f} %" if pct else f"{x:.{digits}f}"
    return str(x)


def ci_text(
    ci: Sequence[float | None] | None, digits: int = 2, pct: bool = True, style: str = "range"
) -> str:
    """A 95 % interval: ``range`` "58.1–61.0 %" (a fraction's CI, one unit), ``span``
    "lo … hi" (each end by ``fmt``), ``points`` "+1.2 … +3.4" (a difference of fractions in
    percentage points), ``signed`` "[+1.2, +3.4]" (the findings' evidence; a missing end reads 0)."""
    lo, hi = (None, None) if ci is None else (ci[0], ci[1])
    if style == "range":
        if lo is None or hi is None:
            return MISSING
        if pct:
            return f"{100 * lo:.1f}–{100 * hi:.1f} %"
        return f"{lo:.{digits}f}–{hi:.{digits}f}"
    if style == "points":
        return f"{points(lo)} … {points(hi)}"
    if style == "signed":
        lo, hi = lo or 0.0, hi or 0.0
        if pct:
            return f"[{100 * lo:+.1f}, {100 * hi:+.1f}]"
        return f"[{lo:+.{digits}f}, {hi:+.{digits}f}]"
    return f"{fmt(lo, digits, pct)} … {fmt(hi, digits, pct)}"


def points(x: float | None) -> str:
    """A difference of fractions in signed percentage points ("+1.2")."""
    return MISSING if x is None else f"{100 * x:+.1f}"
