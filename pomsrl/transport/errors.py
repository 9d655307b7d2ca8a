"""Errors of the distributed runtime: bad messages, bad configuration, vanished peers."""

from pomsrl.errors import PomsrlError


class TransportError(PomsrlError):
    """Base class of errors of the Zenoh transport and its services."""


class ProtocolError(TransportError):
    """A message could not be decoded; the text names the field and the byte offset."""


class ZenohConfigError(TransportError):
    """A Zenoh configuration file or endpoint is invalid (the text names file and key)."""


class RemoteRefused(TransportError):
    """A peer dropped a request and said why (an ERROR message); the text is the peer's."""


class PeerUnavailable(TransportError):
    """A process on the other side is gone or did not answer in time."""


class MonitorUnavailable(PeerUnavailable):
    """No monitor process answers (killed, not started, or unreachable)."""


class CosimUnavailable(PeerUnavailable):
    """The co-simulation process of this run/worker is gone or does not answer."""
