"""VT store: the database of virtual trails (design §3.5), its replication and its clients.

Public: the interface types, ``InprocStore`` (in process, ``StoreClient``) and, for the bus,
``BusStore`` (``AsyncStoreClient``, in ``services.vt_store.bus_client``).
"""

from services.vt_store.core import DEFAULT_CAPACITY, Database
from services.vt_store.inproc import InprocStore
from services.vt_store.types import (
    ORDER_STRIDE,
    VT,
    AsyncStoreClient,
    Delta,
    Insert,
    NearQuery,
    StoreClient,
    StoreReader,
    VTId,
    WriteBatch,
    vt_id,
)

__all__ = [
    "DEFAULT_CAPACITY",
    "ORDER_STRIDE",
    "VT",
    "AsyncStoreClient",
    "Database",
    "Delta",
    "InprocStore",
    "Insert",
    "NearQuery",
    "StoreClient",
    "StoreReader",
    "VTId",
    "WriteBatch",
    "vt_id",
]
