"""Experiments: campaigns, sweeps, the paper's reproduction and the study, over either wiring.

Public:
- ``inproc.run(request) -> RunResult``: the cores wired in one process (``--transport inproc``);
- ``bus_runner.bus_transport``: runs over Zenoh through the deployed services (``--transport zenoh``);
- ``campaign`` / ``sweep``: plans with common seeds, ``execute`` on a pool with a progress bar;
- ``overrides``: ``--set`` / ``--config`` settings routed to request, agent or world;
- ``figures`` / ``report``: the paper's figures and tables, report.md;
- ``reproduction``: ``cpt reproduce``'s report; ``findings``: the paper's findings judged once;
- ``study``: the study (``cpt study``), a plan of parts and the tables of docs/results.md;
- ``cli.register(subparsers)``: ``cpt run / campaign / sweep / reproduce / study``.

Depends on ``services.tracker`` (records, metrics, storage) and on the services it wires.
"""
