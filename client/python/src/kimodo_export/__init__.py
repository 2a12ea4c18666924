"""kimodo_export: push Kimodo motion batches to kimodo-exportd (KXP1 protocol, see
proto/PROTOCOL.md in the project) from Python; numpy only.

    from kimodo_export import Client
    with Client("unix:/run/kimodo-exportd/sock") as kx:
        paths = kx.export("runs/walk", model="Kimodo-SOMA-RP-v1", arrays=output,
                          formats=["npz", "bvh"])
"""
from .arrays import SkippedArrayWarning, WIRE_DTYPES
from .client import DEFAULT_TIMEOUT, Client, check_reply, read_token_file
from .errors import (ConnectFailedError, ConnectionClosedError, DaemonError,
                     DaemonTimeoutError, ExportError, InvalidRequestError, KimodoExportError,
                     ProtocolError, TransportError)
from .request import OPTIONS, Request

__version__ = "0.1.0"

__all__ = [
    "Client", "DEFAULT_TIMEOUT", "OPTIONS", "Request", "WIRE_DTYPES", "check_reply",
    "read_token_file", "SkippedArrayWarning", "KimodoExportError", "ExportError",
    "DaemonError", "InvalidRequestError", "TransportError", "ConnectFailedError",
    "ConnectionClosedError", "DaemonTimeoutError", "ProtocolError", "__version__",
]
