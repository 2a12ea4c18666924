"""Exceptions of the client. Every one derives from KimodoExportError:

- ExportError: the daemon answered ok=false (any op); carries its `code` and `message`.
- InvalidRequestError (also a ValueError): the request cannot be built here (an array with
  no dtype or shape the protocol can carry, a value JSON cannot hold); nothing was sent.
  Its `code` is the one the daemon gives the same mistake (bad_shape, bad_request, ...).
- TransportError (also an OSError) and its kinds: ConnectFailedError, ConnectionClosedError,
  DaemonTimeoutError (also a TimeoutError); ProtocolError for bytes that are not KXP1.
"""


class KimodoExportError(Exception):
    """Base of every error this package raises."""


class ExportError(KimodoExportError):
    """An error reply from the daemon: branch on `code` (section 8 of PROTOCOL.md; a code
    this client does not know is still a failure), show `message` to people."""

    def __init__(self, code, message, id=None, reply=None):
        super().__init__("%s: %s" % (code, message))
        self.code = code
        self.message = message
        self.id = id
        self.reply = reply if reply is not None else {}


DaemonError = ExportError


class InvalidRequestError(KimodoExportError, ValueError):
    """A request refused before sending; `code` as the daemon would name the problem."""

    def __init__(self, code, message):
        super().__init__("%s: %s" % (code, message))
        self.code = code
        self.message = message


class TransportError(KimodoExportError, OSError):
    """The connection failed; the request's fate is unknown unless a reply said otherwise.
    `code` is "io_error", as the C client reports transport failures."""

    code = "io_error"

    @property
    def message(self):
        return str(self)


class ConnectFailedError(TransportError, ConnectionError):
    """Could not connect to the daemon's socket."""


class ConnectionClosedError(TransportError, ConnectionError):
    """The daemon closed the connection before the reply came."""


class DaemonTimeoutError(TransportError, TimeoutError):
    """The daemon made no progress (nothing read or written) for the client's timeout."""


class ProtocolError(TransportError):
    """The daemon sent bytes that are not a KXP1 reply."""
    code = "bad_frame"
