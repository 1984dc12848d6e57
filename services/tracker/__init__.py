"""The tracker: records runs, computes the paper's metrics (SPEC 5), runs campaigns and sweeps.

Public:
- ``metrics``: ``run_metrics``, ``cell_summary``, ``paired_difference`` (pure, from Track-Out records);
- ``records.RunResult``: one finished run, whichever wiring ran it;
- ``inproc.run(request) -> RunResult``: the cores wired in one process (``--transport inproc``);
- ``campaign`` / ``sweep``: plans with common seeds, ``execute`` on a pool with a progress bar;
- ``figures`` / ``report``: the paper's figures and tables, report.md;
- ``cli.register(subparsers)``: ``cpt run / campaign / sweep / reproduce``;
- ``python -m services.tracker``: the tracker service (``service.py``, core in ``collector.py``).
"""
