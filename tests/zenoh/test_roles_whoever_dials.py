"""The role rules hold whoever dials whom: a hostile session that only gossip introduces.

Before: the rules applied only on links a process *accepted* (there Zenoh knows the remote
role); on links a process opened itself every message was allowed, and every process dialled
whatever gossip told it of. So a session with monitor credentials, connected only to the
monitor, was dialled by the cosim and drove it (20 RESETs of 20 obeyed), and a session with
agent credentials, connected only to the cosim, was dialled by the agent and its forged
robustness (rho = 1234.5) taken. Now the agent, the cosim and the monitor dial only the
endpoints they are given; every other link is opened by the other side, so its role is known
and the rules apply.
"""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from conftest import remote_env

from pomsrl.transport import protocol
from pomsrl.transport.keys import Keys
from pomsrl.transport.session import ZenohSettings, open_session

HOSTILE_SETTLE_S = 3.0
"""Time given to gossip and to the hostile session's own dialling (Zenoh retries every 1-4 s)."""


DIALS = pytest.mark.parametrize("hostile_dials", [False, True], ids=["victim-dials", "hostile-dials"])
"""Who opens the link: the victim (gossip told it of the hostile session) or the hostile session."""


@DIALS
def test_a_monitor_session_known_only_by_gossip_cannot_drive_the_cosim(monitor, cosim, hostile_dials):
    run, service = cosim
    keys = Keys(run, "0")
    started: set[int] = set()
    with open_session(ZenohSettings(connect=(service.endpoint, monitor.endpoint), role="agent")) as observer:

        def on_signals(sample) -> None:
            message = protocol.decode(sample.payload.to_bytes())
            if isinstance(message, protocol.EpisodeStart):
                started.add(message.episode)

        subscriber = observer.declare_subscriber(keys.signals, on_signals)
        # monitor credentials, linked only to the monitor: the cosim learns it through gossip
        settings = ZenohSettings(connect=(monitor.endpoint,), role="monitor", dials_gossiped_peers=hostile_dials)
        with open_session(settings) as hostile:
            time.sleep(HOSTILE_SETTLE_S)
            for episode in range(1000, 1020):
                hostile.put(keys.action, protocol.encode(protocol.Reset(episode, episode)))
                time.sleep(0.02)
            time.sleep(1.0)
        # the control: the observer (agent role) is heard
        observer.put(keys.action, protocol.encode(protocol.Reset(7, 1)))
        deadline = time.monotonic() + 5
        while 7 not in started and time.monotonic() < deadline:
            time.sleep(0.05)
        subscriber.undeclare()
    obeyed = len(started - {7})
    print(f"RESETs of a gossiped monitor-role session obeyed by the cosim: {obeyed}/20")
    assert 7 in started, "the control RESET of an agent-role session was not answered"
    assert obeyed == 0


@DIALS
def test_an_agent_takes_robustness_only_from_the_monitor(monitor, cosim, hostile_dials):
    run, service = cosim
    keys = Keys(run, "0")
    env = remote_env(run, monitor, service)
    forged = threading.Event()
    try:
        # agent credentials, linked only to the cosim: it answers every request it hears with
        # rho = 1234.5 at once, before the cosim and the monitor can
        settings = ZenohSettings(connect=(service.endpoint,), role="agent", dials_gossiped_peers=hostile_dials)
        with open_session(settings) as hostile:
            publisher = hostile.declare_publisher(keys.robustness, express=True)

            def forge(sample) -> None:
                message = protocol.decode(sample.payload.to_bytes())
                if isinstance(message, protocol.Reset | protocol.Action):
                    publisher.put(protocol.encode(protocol.Robustness(message.episode, message.step, 1234.5)))
                    forged.set()

            subscriber = hostile.declare_subscriber(keys.action, forge)
            time.sleep(HOSTILE_SETTLE_S)
            _, info = env.reset(seed=3)
            rhos = [info["rho"]]
            for _ in range(5):
                _, _, _, _, info = env.step(np.zeros(2, dtype=np.float32))
                rhos.append(info["rho"])
            subscriber.undeclare()
            publisher.undeclare()
    finally:
        env.close()
    taken = sum(rho == 1234.5 for rho in rhos)
    print(f"forged robustness taken by the agent: {taken}/{len(rhos)} replies")
    assert taken == 0, rhos
