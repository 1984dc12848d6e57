"""Experiments: campaigns, sweeps, the paper's reproduction and the study, over either wiring.

Public:
- ``inproc.run(request) -> RunResult``: the cores wired in one process (``--transport inproc``);
- ``bus_runner.bus_transport``: runs over Zenoh through the deployed services (``--transport zenoh``);
- ``execution``: ``Execution`` (typed settings of a campaign or sweep), ``run_campaign``, ``run_sweep``;
- ``campaign`` / ``sweep``: plans with common seeds, ``execute`` on a pool with a progress bar;
- ``paired``: paired bootstrap differences between cells on common seeds;
- ``overrides``: ``--set`` / ``--config`` settings routed to request, agent or world;
- ``figures`` / ``report``: the paper's figures and tables, report.md; ``text``: ``fmt``, ``ci_text``;
- ``reproduction``: ``cpt reproduce``'s report; ``findings``: the paper's findings judged once;
- ``study``: the study (``cpt study``; ``run_study`` as a library call), its plan and tables;
- ``cli.register(subparsers)``: ``cpt run / campaign / sweep / reproduce / study``.

Depends on ``services.tracker`` (records, metrics, storage) and on the services it wires.
"""
