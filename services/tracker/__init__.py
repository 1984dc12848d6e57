"""The tracker service: records runs and computes the paper's metrics (design §5).

Public:
- ``metrics``: ``run_metrics``, ``cell_summary`` (pure, from Track-Out records);
- ``records.RunResult``: one finished run, whichever wiring ran it;
- ``storage.RunStore``: finished runs in SQLite, keyed by request;
- ``bootstrap``: the seeded bootstrap intervals behind every CI;
- ``python -m services.tracker``: the tracker service (``service.py``, core in ``collector.py``);
- ``VERSION``: the package version written into every summary.json.

Campaigns, sweeps, reports, figures and the study live in ``services.experiments``.
"""

from importlib.metadata import version

# The single version: pyproject's, read from the installed package's metadata.
VERSION: str = version("cpt-vtf")
