"""Who may talk to a pomsrl process: Zenoh user/password authentication and access control.

Without this, anyone who can reach a listening port owns the run (issue 12): a third-party
session sent RESET and ACTION and the cosim obeyed, and forged ROBUSTNESS was accepted. Both
mechanisms are Zenoh's own, configured here for every session pomsrl opens:

- **Authentication** (``transport/auth/usrpwd``): every process has a *role* (``cosim``,
  ``monitor``, ``agent``, ``router``) and presents that user name with its password when it
  connects; every process checks whoever connects to it against the credentials file (Zenoh's
  ``dictionary_file``: ``user:password`` lines). A session without the file's credentials, or
  with a wrong password, is refused while the link is being opened: it never sees a key.
- **Access control** (``access_control``): on the links a process accepted, Zenoh knows the
  remote role and applies :func:`acl_config`: each role may publish only the keys it owns
  (:data:`ROLE_WRITES`) and declare only its own liveliness tokens and queryables. A monitor
  cannot drive a cosim, an agent cannot forge robustness, a cosim cannot pose as a monitor.

Zenoh's user/password scheme authenticates the *connecting* side only: on a link a process
opened itself (to an endpoint named by ``--connect``), the other side's role is not known,
and the default permission (allow) applies — the process trusts the endpoint it was told to
use, as it did before. Where the listening side must be authenticated too (several hosts,
anyone on the network), use mutual TLS (``configs/multi_host.json5``): then both ends prove
themselves with certificates of one CA, on top of the passwords.

The credentials file holds every role's password, because every process checks every other;
it is created readable by its owner only (0600) and refused if group or others can read it.
The default file is per user, ``$POMSRL_CACHE/credentials/zenoh-users.txt``, created on first
use, so services started by hand by one user find each other without options; ``pomsrl demo``
makes a fresh one per demo. ``--credentials none`` switches both mechanisms off (a warning is
logged), for third-party processes that cannot be configured.
"""

from __future__ import annotations

import json
import logging
import os
import secrets
import stat
from pathlib import Path
from typing import TYPE_CHECKING, Any

from pomsrl.paths import cache_dir, read_text
from pomsrl.transport.errors import ZenohConfigError

if TYPE_CHECKING:
    import zenoh

logger = logging.getLogger(__name__)

ROLES = ("cosim", "monitor", "agent", "router")
"""The user names of the credentials file, one per kind of process."""

DISABLED = "none"
"""The ``--credentials`` value that turns authentication and access control off."""

ROLE_WRITES: dict[str, tuple[str, ...]] = {
    "agent": ("pomsrl/*/*/action",),
    "cosim": ("pomsrl/*/*/signals", "pomsrl/*/*/error"),
    "monitor": ("pomsrl/*/*/robustness", "pomsrl/*/*/error"),
}
"""Keys each role may put (a router forwards for the others and is not restricted)."""

_WRITABLE = ("pomsrl/*/*/action", "pomsrl/*/*/signals", "pomsrl/*/*/robustness", "pomsrl/*/*/error")
_TOKENS = {
    "agent": "pomsrl/*/*/alive/agent",
    "cosim": "pomsrl/*/*/alive/cosim/**",
    "monitor": "pomsrl/_service/monitor/*",
}
_QUERYABLE = "pomsrl/_service/monitor/*/info"


def default_path() -> Path:
    """The per-user credentials file used when none is given."""
    return cache_dir() / "credentials" / "zenoh-users.txt"


def create(path: Path) -> Path:
    """Write a new credentials file with a random password per role, readable by the owner only.

    An existing file is left as it is (services of one user share it); the folder is made 0700.
    """
    path.parent.mkdir(parents=True, exist_ok=True, mode=0o700)
    lines = "".join(f"{role}:{secrets.token_urlsafe(24)}\n" for role in ROLES)
    try:
        descriptor = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    except FileExistsError:
        return path
    except OSError as error:
        raise ZenohConfigError(f"cannot create the credentials file {path}: {error}") from error
    with os.fdopen(descriptor, "w") as handle:
        handle.write(lines)
    logger.info("created Zenoh credentials %s (readable by you only)", path)
    return path


def read(path: Path) -> dict[str, str]:
    """The role -> password table of ``path``, refused with the fix when unsafe or incomplete."""
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        raise ZenohConfigError(
            f"credentials file {path} does not exist: give the file the other processes use "
            "(--credentials FILE), or leave the option out to use the per-user default"
        ) from None
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise ZenohConfigError(
            f"credentials file {path} can be read by other users (mode {stat.filemode(mode)}): "
            f"run `chmod 600 {path}`; its passwords let anyone drive your runs"
        )
    table: dict[str, str] = {}
    text = read_text(path, "credentials file", ZenohConfigError, max_bytes=64 * 1024)  # a few short lines
    for number, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        user, sep, password = line.partition(":")
        if not sep or not user.strip() or not password.strip():
            raise ZenohConfigError(f"{path}:{number}: write each line as user:password")
        table[user.strip()] = password.strip()
    missing = [role for role in ROLES if role not in table]
    if missing:
        raise ZenohConfigError(
            f"credentials file {path} has no password for {', '.join(missing)}; "
            f"it needs one line per role ({', '.join(ROLES)})"
        )
    return table


def resolve(credentials: str | None) -> Path | None:
    """The credentials file a process uses: ``None`` = the per-user default (created if
    missing), ``"none"`` = authentication off (returns None), else the given path."""
    if credentials == DISABLED:
        return None
    if credentials is None:
        return create(default_path())
    return Path(credentials)


def acl_config() -> dict[str, Any]:
    """Zenoh ``access_control``: per remote role, deny what the role does not own (see module doc)."""
    rules: list[dict[str, Any]] = []
    policies = []
    for role in ("agent", "cosim", "monitor"):
        foreign = [key for key in _WRITABLE if key not in ROLE_WRITES[role]]
        tokens = [key for other, key in _TOKENS.items() if other != role]
        ids = [f"{role}-writes", f"{role}-tokens"]
        rules.append(_rule(ids[0], ["put", "delete"], foreign))
        rules.append(_rule(ids[1], ["liveliness_token"], tokens))
        if role != "monitor":
            ids.append(f"{role}-queryables")
            rules.append(_rule(ids[2], ["declare_queryable", "reply"], [_QUERYABLE]))
        policies.append({"rules": ids, "subjects": [role]})
    return {
        "enabled": True,
        "default_permission": "allow",
        "rules": rules,
        "subjects": [{"id": role, "usernames": [role]} for role in ("agent", "cosim", "monitor")],
        "policies": policies,
    }


def _rule(rule_id: str, messages: list[str], keys: list[str]) -> dict[str, Any]:
    return {"id": rule_id, "permission": "deny", "flows": ["ingress"], "messages": messages, "key_exprs": keys}


def apply(config: zenoh.Config, role: str, credentials: str | None) -> Path | None:
    """Configure ``config`` for ``role`` with the credentials file; returns the file used.

    A config whose own file already sets ``transport/auth/usrpwd/user`` is left to the user.
    """
    if role not in ROLES:
        raise ZenohConfigError(f"unknown Zenoh role {role!r}; roles: {', '.join(ROLES)}")
    if json.loads(config.get_json("transport/auth/usrpwd/user") or "null") is not None:
        return None
    path = resolve(credentials)
    if path is None:
        logger.warning(
            "Zenoh authentication is off (--credentials none): any process that reaches this one can drive it"
        )
        return None
    password = read(path)[role]
    usrpwd = {"user": role, "password": password, "dictionary_file": str(path.resolve())}
    config.insert_json5("transport/auth/usrpwd", json.dumps(usrpwd))
    config.insert_json5("access_control", json.dumps(acl_config()))
    return path
