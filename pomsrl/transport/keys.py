"""Key expressions of the pomsrl protocol (docs/protocol.md, "Key expressions").

Everything lives under ``pomsrl/<run>/<worker>/``; run and worker names are restricted to
``[A-Za-z0-9_-]`` and may not start with ``_`` (``pomsrl/_service/`` is reserved for
process-wide tokens), so a key never needs escaping and a wildcard never matches by accident.
"""

from __future__ import annotations

import re

from pomsrl.transport.errors import TransportError

ROOT = "pomsrl"
SERVICE = f"{ROOT}/_service"
MONITOR_TOKENS = f"{SERVICE}/monitor/*"
"""Liveliness tokens of monitor processes (one per process, the last chunk is its Zenoh id)."""
ALL_SIGNALS = f"{ROOT}/*/*/signals"
"""What a monitor subscribes to: the signals of every run and worker."""

_NAME = re.compile(r"[A-Za-z0-9-][A-Za-z0-9_-]{0,63}")


def check_name(kind: str, name: str) -> str:
    """Return ``name`` if it is a valid run/worker name, else raise a specific error."""
    if not _NAME.fullmatch(name):
        raise TransportError(
            f"{kind} name {name!r} is not allowed: use 1-64 characters of A-Z a-z 0-9 _ - "
            "not starting with '_' (it becomes one chunk of a Zenoh key expression)"
        )
    return name


class Keys:
    """The key expressions of one (run, worker) pair."""

    def __init__(self, run: str, worker: str) -> None:
        self.run = check_name("run", run)
        self.worker = check_name("worker", worker)
        base = f"{ROOT}/{run}/{worker}"
        self.action = f"{base}/action"
        """agent -> cosim: RESET and ACTION requests."""
        self.signals = f"{base}/signals"
        """cosim -> monitor and agent: EPISODE_START and STEP."""
        self.robustness = f"{base}/robustness"
        """monitor -> agent: ROBUSTNESS."""
        self.error = f"{base}/error"
        """any -> the sender: ERROR, a message that was dropped and why."""
        self.cosim_token = f"{base}/alive/cosim"
        """Liveliness token of the cosim process serving this worker."""
        self.supervisor_token = f"{base}/alive/cosim/supervisor"
        """Liveliness token of the supervisor of that cosim process (it reports the child's crashes)."""
        self.agent_token = f"{base}/alive/agent"
        """Liveliness token of the agent (client) of this worker."""

    @classmethod
    def from_key(cls, key: str) -> Keys:
        """The keys of the (run, worker) a concrete key like ``pomsrl/r/w/signals`` belongs to."""
        parts = key.split("/")
        if len(parts) < 4 or parts[0] != ROOT:
            raise TransportError(f"key {key!r} is not of the form {ROOT}/<run>/<worker>/<topic>")
        return cls(parts[1], parts[2])


def monitor_token(zid: str) -> str:
    """Liveliness token of the monitor process whose Zenoh session id is ``zid``."""
    return f"{SERVICE}/monitor/{zid}"
