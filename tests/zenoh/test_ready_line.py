"""A service started without ``--listen`` says in its ready line where it listens and with which credentials.

Before, ``pomsrl monitor serve``, ``pomsrl cosim serve`` and ``pomsrl router`` printed only
``... ready`` while listening on a port the kernel had picked, so nobody could connect to them.
Each test starts one of them without ``--listen``, reads the endpoint and the credentials file
from its ready line, and connects an authenticated session there.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest
from conftest import LIFETIME, new_run

from pomsrl.transport import auth
from pomsrl.transport.session import ZenohSettings, open_session

READY = re.compile(
    r"(?P<service>\w+) ready: (?:run \S+ worker \S+; )?listening on (?P<endpoints>\S+(?:, \S+)*); "
    r"credentials (?P<credentials>\S+) \(role (?P<role>\w+)\)"
)
LINK_TIMEOUT_S = 10.0


def ready_line(arguments: list[str], environment: dict[str, str]) -> tuple[subprocess.Popen[str], str]:
    """Start ``python -m pomsrl ARGUMENTS`` and return it with the first line it printed."""
    process = subprocess.Popen(
        [sys.executable, "-m", "pomsrl", *arguments, "--lifetime", LIFETIME],
        stdout=subprocess.PIPE,
        stderr=subprocess.DEVNULL,
        stdin=subprocess.DEVNULL,
        text=True,
        env={**os.environ, **environment},
    )
    assert process.stdout is not None
    return process, process.stdout.readline().strip()


def linked(endpoint: str, credentials: str) -> bool:
    """Whether an authenticated agent session that connects to ``endpoint`` gets a link there."""
    with open_session(ZenohSettings(connect=(endpoint,), role="agent", credentials=credentials)) as session:
        deadline = time.monotonic() + LINK_TIMEOUT_S
        while time.monotonic() < deadline:
            if list(session.info.peers_zid()) or list(session.info.routers_zid()):
                return True
            time.sleep(0.05)
    return False


@pytest.mark.parametrize(
    ("arguments", "role"),
    [(["monitor", "serve"], "monitor"), (["cosim", "serve", "--run", new_run()], "cosim"), (["router"], "router")],
    ids=["monitor", "cosim", "router"],
)
def test_a_service_without_listen_prints_an_endpoint_one_can_connect_to(tmp_path, arguments, role) -> None:
    credentials = auth.create(tmp_path / "credentials" / "users.txt")
    process, line = ready_line([*arguments, "--credentials", str(credentials)], {})
    try:
        found = READY.fullmatch(line)
        assert found, line
        assert (found["service"], found["role"]) == (role, role)
        assert found["credentials"] == str(credentials.resolve())
        endpoints = found["endpoints"].split(", ")
        assert all(re.fullmatch(r"tcp/127\.0\.0\.1:\d+", endpoint) for endpoint in endpoints), endpoints
        assert linked(endpoints[0], found["credentials"])
    finally:
        process.terminate()
        process.communicate(timeout=30)


def test_the_ready_line_names_the_default_credentials_file_when_none_is_given(tmp_path) -> None:
    process, line = ready_line(["router"], {"POMSRL_CACHE": str(tmp_path)})
    try:
        found = READY.fullmatch(line)
        assert found, line
        assert Path(found["credentials"]) == (tmp_path / "credentials" / "zenoh-users.txt").resolve()
        assert linked(found["endpoints"].split(", ")[0], found["credentials"])
    finally:
        process.terminate()
        process.communicate(timeout=30)
