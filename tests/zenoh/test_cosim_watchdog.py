"""Over Zenoh: the cosim service's watchdog, stop and freeze detection.

Before: under ``pomsrl cosim serve`` an FMU that never returned made the service ignore
SIGTERM and ``--lifetime`` until killed by hand; a SIGSTOPped child was noticed by the agent
after 3.0 s (documented: within the 1 s lease) and a SIGSTOPped supervisor never.
Latencies are printed (``pytest -s``) for the issue's closing note.
"""

from __future__ import annotations

import contextlib
import json
import os
import signal
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import LIFETIME, loopback, new_run, remote_env, start_cosim

from pomsrl.cosim.service import _supervisor_settings
from pomsrl.transport import launch, protocol
from pomsrl.transport.errors import CosimUnavailable
from pomsrl.transport.keys import Keys
from pomsrl.transport.session import ZenohSettings, build_config, open_session

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "cosim"))
from faulty_fmu import faulty_scenario

LEASE_S = 1.0
MARGIN_S = 1.0
"""The documented margin on top of the lease (docs/protocol.md, "Liveness")."""


def _hanging_cosim(tmp_path, *extra: str) -> tuple[str, launch.ServiceProcess]:
    run = new_run()
    scenario = faulty_scenario(tmp_path, 1, at_step=2)
    service = launch.start("cosim", ["cosim", "serve", str(scenario), "--run", run, *extra], loopback())
    return run, service


def _drive_into_the_hang(run: str, service: launch.ServiceProcess) -> tuple[list[protocol.Error], threading.Event]:
    """RESET, then two ACTIONs: the second doStep never returns. Returns the ERRORs seen."""
    keys = Keys(run, "0")
    errors: list[protocol.Error] = []
    arrived = threading.Event()

    def on_error(sample) -> None:
        message = protocol.decode(sample.payload.to_bytes())
        if isinstance(message, protocol.Error):  # not the BUSY reports that come before
            errors.append(message)
            arrived.set()

    started = threading.Event()
    session = open_session(ZenohSettings(connect=(service.endpoint,), role="agent"))
    session.declare_subscriber(keys.error, on_error)
    session.declare_subscriber(keys.signals, lambda sample: started.set())
    deadline = time.monotonic() + 20
    while not started.is_set() and time.monotonic() < deadline:  # until the link and subscriptions are up
        session.put(keys.action, protocol.encode(protocol.Reset(5, 1)))
        started.wait(0.5)
    assert started.is_set(), "the cosim never answered the RESET"
    # the supervisor's report reaches this session once its link here is up (gossip): see its token
    supervised = threading.Event()
    session.liveliness().declare_subscriber(keys.supervisor_token, lambda sample: supervised.set(), history=True)
    assert supervised.wait(20), "no link to the cosim's supervisor"
    for message in (protocol.Action(5, 1, (0.0,)), protocol.Action(5, 2, (0.0,))):
        session.put(keys.action, protocol.encode(message))
        time.sleep(0.1)
    _drive_into_the_hang.sessions.append(session)  # type: ignore[attr-defined]
    return errors, arrived


_drive_into_the_hang.sessions = []  # type: ignore[attr-defined]


@pytest.fixture(autouse=True)
def _close_sessions():
    yield
    for session in _drive_into_the_hang.sessions:  # type: ignore[attr-defined]
        session.close()
    _drive_into_the_hang.sessions.clear()  # type: ignore[attr-defined]


def test_a_hanging_fmu_is_killed_at_the_step_limit_and_reported(tmp_path):
    run, service = _hanging_cosim(tmp_path, "--step-timeout", "1", "--lifetime", LIFETIME)
    try:
        errors, arrived = _drive_into_the_hang(run, service)
        sent = time.monotonic()
        assert arrived.wait(10), "no report of the hanging FMU"
        latency = time.monotonic() - sent
        assert service.process.wait(10) == 1
    finally:
        launch.stop(service)
    (error,) = errors
    assert error.text.startswith(protocol.CRASH_REPORT_PREFIX)
    assert "instance 'bad' (Faulty.fmu) did not return from an FMI call within --step-timeout 1 s" in error.text
    assert (error.episode, error.step) == (5, 2)
    print(f"hang reported {latency:.2f} s after the request (limit 1 s)")


@pytest.mark.parametrize("how", ["sigterm", "lifetime"])
def test_the_service_stops_while_an_fmu_hangs(tmp_path, how):
    extra = ["--step-timeout", "60", "--lifetime", "15" if how == "lifetime" else LIFETIME]
    run, service = _hanging_cosim(tmp_path, *extra)
    try:
        _drive_into_the_hang(run, service)
        time.sleep(0.5)
        asked = time.monotonic()
        if how == "sigterm":
            service.process.send_signal(signal.SIGTERM)
        code = service.process.wait(40)
        stop_s = time.monotonic() - asked
    finally:
        launch.stop(service)
    assert code in (0, 3)  # 3: the child left without the stuck handler (pomsrl.transport.service)
    print(f"stopped by {how} {stop_s:.2f} s after {'the signal' if how == 'sigterm' else 'the hang began'}")
    if how == "sigterm":
        assert stop_s < 5


def _child_pid(supervisor: int) -> int:
    """The FMU child of a cosim supervisor (not multiprocessing's resource tracker)."""
    for child in Path(f"/proc/{supervisor}/task/{supervisor}/children").read_text().split():
        if b"spawn_main" in Path(f"/proc/{child}/cmdline").read_bytes():
            return int(child)
    raise AssertionError("the supervisor has no FMU child")


@pytest.mark.parametrize("frozen", ["child", "supervisor"])
def test_a_frozen_child_or_supervisor_is_noticed_within_the_lease_and_margin(monitor, frozen):
    run = new_run()
    service = start_cosim(run, (monitor.endpoint,))
    env = remote_env(run, monitor, service)
    pid = _child_pid(service.process.pid) if frozen == "child" else service.process.pid
    try:
        env.reset(seed=2)
        env.step(np.zeros(2, dtype=np.float32))
        deadline = time.monotonic() + 20  # this measures detection, not how fast the link forms under load
        while not env.backend.supervisor_linked and time.monotonic() < deadline:
            time.sleep(0.05)
        assert env.backend.supervisor_linked, "no link to the cosim's supervisor"
        os.kill(pid, signal.SIGSTOP)
        stopped = time.monotonic()
        with pytest.raises(CosimUnavailable) as caught:
            for _ in range(100):
                env.step(np.zeros(2, dtype=np.float32))
                time.sleep(0.05)
        latency = time.monotonic() - stopped
    finally:
        with contextlib.suppress(ProcessLookupError):  # a frozen child is killed by its supervisor
            os.kill(pid, signal.SIGCONT)
        env.close()
        launch.stop(service)
    expected = "the cosim process froze" if frozen == "child" else "supervisor"
    assert expected in str(caught.value)
    print(f"frozen {frozen} noticed after {latency:.2f} s (lease {LEASE_S:g} s + margin {MARGIN_S:g} s)")
    assert latency < LEASE_S + MARGIN_S


@pytest.mark.parametrize("host", ["tcp/127.0.0.1", "tcp/[::1]"])
def test_the_child_connects_to_its_supervisors_own_listener(host):
    """The link between the two is up when the child is (it was the supervisor connecting to a
    child not yet listening, and the agent missed the supervisor in about 1 start in 5)."""
    given = ZenohSettings(listen=(f"{host}:7447",), connect=("tcp/127.0.0.1:7448",))
    supervisor, child = _supervisor_settings(given)
    (own,) = supervisor.listen
    assert own.startswith(f"{host}:") and own != f"{host}:7447"
    assert supervisor.connect == given.connect  # the monitor and other peers, as the child
    assert child.listen == given.listen and child.connect == (*given.connect, own)
    # only the supervisor dials the agent: the agent knows its role (it accepted the link), and
    # two sides dialling at once could leave no link
    assert supervisor.dials_gossiped_peers and not child.dials_gossiped_peers
    autoconnect = json.loads(build_config(child).get_json("scouting/gossip/autoconnect"))
    assert autoconnect == {"router": [], "peer": []}
    assert json.loads(build_config(supervisor).get_json("scouting/gossip/autoconnect") or "null") is None
