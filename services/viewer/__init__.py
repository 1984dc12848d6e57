"""The live web view of runs (docs/viewer.md): a service that only subscribes and queries.

- ``scene``: one live run's picture, folded from bus messages (pure core);
- ``replay``: a recorded run's replay bundle, from the tracker's record (pure);
- ``clients``: a watcher's bounded, drop-oldest queue, resynchronised by snapshots;
- ``service``: the bus side; ``web``: the HTTP side (aiohttp); ``app``: both in one process;
- ``mcap_export``: a recorded run as MCAP with Foxglove's schemas (``cpt export``).

Run it with ``python -m services.viewer`` (``cpt up`` does) or ``cpt view``.
"""
