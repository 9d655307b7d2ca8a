"""Opening Zenoh sessions by the project's rules (docs/protocol.md, "Zenoh configuration").

The rules exist because of pitfalls measured here: a peer without explicit listen endpoints
listens on every interface, and the default 10 s lease hides a frozen peer for 10 s. So a
session starts from ``configs/zenoh/default.json5`` (peer mode, multicast scouting off, 1 s
lease) or the user's file, command-line endpoints replace the file's, and when nothing says
where to listen the session listens on ``tcp/127.0.0.1:0`` (loopback, a free port) only.
Every session authenticates with its role's credentials and enforces the access rules of
:mod:`pomsrl.transport.auth`.
"""

from __future__ import annotations

import argparse
import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from pomsrl.transport import auth
from pomsrl.transport.errors import ZenohConfigError

if TYPE_CHECKING:
    import zenoh

CONFIG_DIR = Path(__file__).resolve().parent / "configs"
DEFAULT_CONFIG = CONFIG_DIR / "default.json5"
LOOPBACK_ANY_PORT = "tcp/127.0.0.1:0"
LINK_LIMITS = {"accept_timeout": 5000, "accept_pending": 2000}
"""What ``transport/unicast`` gets in place of Zenoh's defaults (10 000 ms, 100): idle TCP
connections that never authenticate wait at most 5 s each, and 2 000 may wait at once. With
Zenoh's 100, 400 idle connections from anyone filled the queue; the service then closed each new
connection at once, the flood re-opened them, and the churn starved the service's threads: a
running agent timed out, a new one could not connect (docs/protocol.md, "Threat model")."""
_ZENOH_LINK_DEFAULTS = {"accept_timeout": 10000, "accept_pending": 100}
_ENDPOINT = re.compile(r"(tcp|udp|tls|quic|unixsock-stream|ws)/\S+")


@dataclass(frozen=True)
class ZenohSettings:
    """Where a process's Zenoh session listens and whom it connects to."""

    config: str | None = None
    """A Zenoh JSON5 config file; None = configs/zenoh/default.json5."""
    listen: tuple[str, ...] = ()
    """Listen endpoints (replace the file's); none anywhere = tcp/127.0.0.1:0."""
    connect: tuple[str, ...] = ()
    """Endpoints of other processes to connect to (replace the file's when given)."""
    role: str = "agent"
    """Who this process is to the others (:data:`pomsrl.transport.auth.ROLES`)."""
    credentials: str | None = None
    """Credentials file (:mod:`pomsrl.transport.auth`); None = the per-user default, "none" = off."""
    dials_gossiped_peers: bool = False
    """Whether this session opens links to the peers that gossip tells it of. Only the cosim
    supervisor does (it subscribes to nothing: it only reports, and must reach the agent of its
    worker). The role rules apply only on links the *other* side opened (Zenoh's user/password
    scheme authenticates the connecting side), so a process that dialled what gossip named would
    take the messages of any stranger with a password: a monitor-role session linked only to the
    monitor drove the cosim, an agent-role one forged robustness. And when both sides of a
    gossiped pair dial at once, Zenoh may close both links."""


def check_endpoints(what: str, endpoints: Sequence[str]) -> tuple[str, ...]:
    """Return the endpoints if each looks like ``proto/address``, else a specific error."""
    for endpoint in endpoints:
        if not _ENDPOINT.fullmatch(endpoint):
            raise ZenohConfigError(
                f"{what} endpoint {endpoint!r} is not a Zenoh locator: write it as "
                "tcp/HOST:PORT (or tls/HOST:PORT with a TLS config)"
            )
    return tuple(endpoints)


def build_config(settings: ZenohSettings) -> zenoh.Config:
    """The :class:`zenoh.Config` for ``settings`` (see the module docstring)."""
    import zenoh

    path = Path(settings.config) if settings.config else DEFAULT_CONFIG
    if not path.is_file():
        raise ZenohConfigError(f"Zenoh config {path} does not exist (the defaults are in {CONFIG_DIR})")
    try:
        config = zenoh.Config.from_file(str(path))
    except Exception as error:  # zenoh raises ZError with the JSON5/schema message
        raise ZenohConfigError(f"Zenoh config {path} is invalid: {error}") from error
    for key, endpoints in (("listen/endpoints", settings.listen), ("connect/endpoints", settings.connect)):
        if endpoints:
            config.insert_json5(key, json.dumps(list(check_endpoints(key.split("/")[0], endpoints))))
    if not json.loads(config.get_json("listen/endpoints") or "[]"):
        config.insert_json5("listen/endpoints", json.dumps([LOOPBACK_ANY_PORT]))
    for name, value in LINK_LIMITS.items():  # only where the file left Zenoh's default
        key = f"transport/unicast/{name}"
        if json.loads(config.get_json(key)) == _ZENOH_LINK_DEFAULTS[name]:
            config.insert_json5(key, json.dumps(value))
    if not settings.dials_gossiped_peers:
        config.insert_json5("scouting/gossip/autoconnect", json.dumps({"router": [], "peer": []}))
    auth.apply(config, settings.role, settings.credentials)
    return config


def open_session(settings: ZenohSettings) -> zenoh.Session:
    """Open a session; a bind or connect failure becomes a :class:`ZenohConfigError`."""
    return open_config(build_config(settings))


def open_config(config: zenoh.Config) -> zenoh.Session:
    """Open a session with ``config`` (from :func:`build_config`); a bind or connect failure
    becomes a :class:`ZenohConfigError`."""
    import zenoh

    try:
        return zenoh.open(config)
    except Exception as error:
        raise ZenohConfigError(
            f"cannot open a Zenoh session (listen {config.get_json('listen/endpoints')}, connect "
            f"{config.get_json('connect/endpoints')}): {error}; is the port in use, or the address not on this host?"
        ) from error


def pin_listen_ports(config: zenoh.Config) -> None:
    """Give each ``tcp/HOST:0`` listen endpoint of ``config`` a concrete free port.

    A service started without ``--listen`` listens on ``tcp/127.0.0.1:0``, a port the kernel
    would pick when the session opens, which nobody could learn: zenoh-python 1.10 has no call
    for a session's own listen locators (``SessionInfo`` gives ids, transports and links), and
    its admin space, which has them, would be readable by every peer. So the port is picked
    here (free a moment ago; a port taken in between fails the open with a clear error) and the
    ready line (:func:`describe`) can name it.
    """
    from pomsrl.transport.launch import free_port

    endpoints = json.loads(config.get_json("listen/endpoints") or "[]")
    pinned = []
    for endpoint in endpoints:
        protocol, _, address = endpoint.partition("/")
        host, _, port = address.rpartition(":")
        unpinned = protocol in ("tcp", "tls") and port == "0"
        pinned.append(f"{protocol}/{host}:{free_port(host)}" if unpinned else endpoint)
    config.insert_json5("listen/endpoints", json.dumps(pinned))


def describe(config: zenoh.Config) -> str:
    """Where a session opened with ``config`` listens and as whom it authenticates, for a
    service's ready line: ``listening on tcp/127.0.0.1:40213; credentials PATH (role monitor)``.

    ``config`` is the one the session was opened with, after :func:`pin_listen_ports`.
    """
    endpoints = json.loads(config.get_json("listen/endpoints") or "[]")
    where = f"listening on {', '.join(endpoints)}" if endpoints else "listening on no endpoint"
    user = json.loads(config.get_json("transport/auth/usrpwd/user") or "null")
    path = json.loads(config.get_json("transport/auth/usrpwd/dictionary_file") or "null")
    if user is None:
        return f"{where}; no credentials (authentication off)"
    return f"{where}; credentials {path or 'of the Zenoh config'} (role {user})"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """The ``--zenoh``, ``--listen`` and ``--connect`` options every service shares."""
    parser.add_argument(
        "--zenoh",
        metavar="CONFIG",
        default=None,
        help=f"Zenoh JSON5 config (default: {DEFAULT_CONFIG.name}: peer, loopback, no multicast)",
    )
    parser.add_argument(
        "--listen",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="listen endpoint, e.g. tcp/127.0.0.1:7447 (repeatable; default: loopback, free port)",
    )
    parser.add_argument(
        "--connect",
        metavar="ENDPOINT",
        action="append",
        default=[],
        help="endpoint of another pomsrl process or router (repeatable)",
    )
    parser.add_argument(
        "--credentials",
        metavar="FILE",
        default=None,
        help="Zenoh user/password file shared by the processes of a run (default: created in the per-user "
        "cache, readable by you only; 'none' = no authentication)",
    )


def settings_from_args(args: argparse.Namespace, role: str) -> ZenohSettings:
    """Settings of a process of ``role`` from the options :func:`add_arguments` added."""
    return ZenohSettings(args.zenoh, tuple(args.listen), tuple(args.connect), role, args.credentials)
