"""Issue 12, item 1: only the processes of a run, each in its role, can talk to each other.

Real service processes and real Zenoh sessions on loopback: a stranger without credentials
and a session with a wrong password are refused when they connect; an authenticated process
of another role cannot drive the cosim or forge robustness; the three processes work.
"""

from __future__ import annotations

import json
import os
import threading
import time

import numpy as np
import pytest
import zenoh
from conftest import loopback, new_run, remote_env

from pomsrl.transport import auth, protocol
from pomsrl.transport.errors import ZenohConfigError
from pomsrl.transport.keys import Keys
from pomsrl.transport.session import ZenohSettings, build_config, open_session


def _client(endpoint: str, credentials: str, role: str = "agent") -> zenoh.Session:
    """A client-mode session: opening it fails at once when the endpoint refuses the link."""
    config = build_config(ZenohSettings(connect=(endpoint,), role=role, credentials=credentials))
    config.insert_json5("mode", json.dumps("client"))
    config.insert_json5("listen/endpoints", "[]")
    return zenoh.open(config)


def _wrong_credentials(tmp_path) -> str:
    path = auth.create(tmp_path / "other-users.txt")  # same roles, other passwords
    return str(path)


def test_a_stranger_without_credentials_is_refused(cosim):
    _, service = cosim
    with pytest.raises(zenoh.ZError):
        _client(service.endpoint, auth.DISABLED)


def test_a_wrong_password_is_refused(cosim, tmp_path):
    _, service = cosim
    with pytest.raises(zenoh.ZError):
        _client(service.endpoint, _wrong_credentials(tmp_path))
    # the right file opens (the control that the refusal is about the password)
    _client(service.endpoint, None).close()


def _episode_starts(run: str, monitor, cosim, sender_role: str, sender_credentials: str | None) -> list[bytes]:
    """What an authenticated observer sees on the signals key after ``sender`` sends a RESET."""
    keys = Keys(run, "0")
    seen: list[bytes] = []
    arrived = threading.Event()

    def on_signals(sample: zenoh.Sample) -> None:
        seen.append(sample.payload.to_bytes())
        arrived.set()

    with open_session(ZenohSettings(connect=(cosim.endpoint, monitor.endpoint), role="agent")) as observer:
        subscriber = observer.declare_subscriber(keys.signals, on_signals)
        settings = ZenohSettings(connect=(cosim.endpoint,), role=sender_role, credentials=sender_credentials)
        sender = open_session(settings)
        try:
            time.sleep(0.5)  # the sender's link and the observer's subscription are in place
            sender.put(keys.action, protocol.encode(protocol.Reset(77, 3)))
            arrived.wait(1.5)
        finally:
            sender.close()
            subscriber.undeclare()
    return seen


def test_a_peer_without_credentials_cannot_drive_the_cosim(monitor, cosim):
    run, service = cosim
    assert _episode_starts(run, monitor, service, "agent", auth.DISABLED) == []


def test_only_the_agent_role_drives_the_cosim(monitor, cosim):
    run, service = cosim
    assert _episode_starts(run, monitor, service, "monitor", None) == []  # authenticated, wrong role
    (start,) = _episode_starts(run, monitor, service, "agent", None)
    assert isinstance(protocol.decode(start), protocol.EpisodeStart)


def test_only_the_monitor_role_publishes_robustness():
    """A listening session (as the agent's) drops ROBUSTNESS from every role but the monitor's."""
    key = f"pomsrl/{new_run()}/0/robustness"
    got: list[str] = []
    locator = loopback()
    with open_session(ZenohSettings(listen=(locator,), role="agent")) as listener:
        subscriber = listener.declare_subscriber(key, lambda sample: got.append(sample.payload.to_string()))
        for role in ("cosim", "agent", "router", "monitor"):
            with open_session(ZenohSettings(connect=(locator,), role=role)) as sender:
                time.sleep(0.3)
                sender.put(key, role)
                time.sleep(0.2)
        subscriber.undeclare()
    assert got == ["router", "monitor"]  # a router forwards for others; cosim and agent are refused


def test_the_three_processes_work_with_the_demo_credentials(monitor, cosim):
    run, service = cosim
    env = remote_env(run, monitor, service)
    try:
        _, info = env.reset(seed=1)
        _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
        assert np.isfinite(info["rho"])
    finally:
        env.close()


def test_a_credentials_file_others_can_read_is_refused(tmp_path):
    path = auth.create(tmp_path / "users.txt")
    assert os.stat(path).st_mode & 0o777 == 0o600
    os.chmod(path, 0o640)
    with pytest.raises(ZenohConfigError, match=r"can be read by other users .*chmod 600"):
        build_config(ZenohSettings(credentials=str(path)))


def test_a_credentials_file_without_every_role_is_refused(tmp_path):
    path = tmp_path / "users.txt"
    path.write_text("agent:x\ncosim:y\n")
    path.chmod(0o600)
    with pytest.raises(ZenohConfigError, match="has no password for monitor, router"):
        build_config(ZenohSettings(credentials=str(path)))
