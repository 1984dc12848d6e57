"""VT store: the database of virtual trails (SPEC 3.5), its replication and its clients."""
