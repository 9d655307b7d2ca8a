"""Issue 12: property-based fuzzing of every protocol decoder behind the services.

For any payload a service receives, it answers with exactly one message; when that answer is
an ERROR, the service's state is exactly what it was before (no episode ended, no step taken,
no monitor state created). The services run in-process on a recording loop (the Zenoh part is
covered by test_faults.py), so thousands of inputs take seconds. Inputs per class: random
bytes, a valid header with a random body, mutations (bit flips, truncation, extension) of
valid messages, and well-formed messages with hostile values (overrides of every JSON type,
non-finite actions, tiny dt, wrong shapes). ``pytest -s`` prints the outcome counts.
"""

from __future__ import annotations

import collections
import json
import math
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from pomsrl.carfollowing.defaults import resolve_spec, scenario_file
from pomsrl.carfollowing.env import CarFollowingConfig
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import load_scenario
from pomsrl.cosim.service import CosimService
from pomsrl.monitor.service import MonitorService, MonitorServiceConfig
from pomsrl.transport import protocol
from pomsrl.transport.errors import ProtocolError
from pomsrl.transport.keys import Keys

OUTCOMES: collections.Counter = collections.Counter()
EXAMPLES = 400
FUZZ = settings(max_examples=EXAMPLES, deadline=None, suppress_health_check=list(HealthCheck), database=None)


class RecordingLoop:
    """What the services need of a ServiceLoop: publishers whose puts are recorded."""

    def __init__(self) -> None:
        self.sent: list[tuple[str, bytes]] = []

    def publisher(self, key: str):
        loop = self

        class Publisher:
            def put(self, data: bytes) -> None:
                loop.sent.append((key, data))

        return Publisher()


@pytest.fixture(scope="module")
def cosim():
    keys = Keys("fuzz", "0")
    sim = CoSimulation(load_scenario(scenario_file("car_following")))
    loop = RecordingLoop()
    service = CosimService([sim], keys, loop)
    yield service, loop
    sim.close()


@pytest.fixture(scope="module")
def monitor():
    from pomsrl.carfollowing.safety import SafeDistanceParams, safe_distance_signals

    config = CarFollowingConfig()
    params = SafeDistanceParams.from_scenario(load_scenario(scenario_file(config.scenario)), {}, "--param")
    loop = RecordingLoop()
    service = MonitorService(
        MonitorServiceConfig(
            spec=resolve_spec(config.spec).text, derived=tuple(safe_distance_signals(params, "derived"))
        ),
        loop,
    )
    yield service, loop


def _cosim_state(service: CosimService) -> tuple:
    sim = service.sim
    return (service.episode, service.running, sim.step_index, sim.time, sim.signals, service.batch.episode)


def _monitor_state(service: MonitorService) -> tuple:
    episodes = tuple(
        (w, s.episode, s.next_step, s.monitor.step, s.monitor.robustness) for w, s in service.episodes.items()
    )
    batches = tuple((w, s.episode, s.next_step) for w, s in service.batches.items())
    return episodes, batches, service.state_bytes


def _check(service, loop, state_of, key: str, payload: bytes, label: str) -> None:
    before = state_of(service)
    loop.sent.clear()
    service.handle(key, payload)
    assert len(loop.sent) <= 1, loop.sent  # one answer at most (none: a FAILED step ends a monitor episode)
    if not loop.sent:
        OUTCOMES[f"{label}: no reply"] += 1
        return
    topic, reply = loop.sent[0]
    message = protocol.decode(reply)
    if isinstance(message, protocol.Error):
        assert topic.endswith("/error") and message.text
        assert "internal error" not in message.text, message.text  # every refusal is a known one
        assert state_of(service) == before, message.text
        OUTCOMES[f"{label}: ERROR, state unchanged"] += 1
    else:
        OUTCOMES[f"{label}: answered"] += 1


def _header(kind: int, episode: int = 1, step: int = 0) -> bytes:
    return struct.pack("<2sBBII", b"PS", 1, kind, episode, step)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3),
    max_leaves=6,
)


def _valid_requests(service: CosimService) -> list[bytes]:
    episode = service.episode or 1
    step = service.sim.step_index + 1
    return [
        protocol.encode(protocol.Reset(9, 1, {"ego.v0": 12.0})),
        protocol.encode(protocol.Action(episode, step, (0.5, 0.0))),
        protocol.encode(protocol.BatchReset(3, (1,))),
    ]


@st.composite
def mutated(draw, messages: list[bytes]) -> bytes:
    data = bytearray(draw(st.sampled_from(messages)))
    for _ in range(draw(st.integers(1, 4))):
        choice = draw(st.integers(0, 2))
        if choice == 0 and data:
            index = draw(st.integers(0, len(data) - 1))
            data[index] ^= 1 << draw(st.integers(0, 7))
        elif choice == 1:
            del data[draw(st.integers(0, len(data))) :]
        else:
            data += draw(st.binary(max_size=16))
    return bytes(data)


@pytest.fixture(autouse=True, scope="module")
def report():
    yield
    for outcome, count in sorted(OUTCOMES.items()):
        print(f"{count:6d}  {outcome}")


@FUZZ
@given(data=st.binary(max_size=64))
def test_cosim_random_bytes(cosim, data):
    _check(*cosim, _cosim_state, "pomsrl/fuzz/0/action", data, "cosim random bytes")


@FUZZ
@given(kind=st.integers(0, 12), step=st.integers(0, 3), body=st.binary(max_size=48))
def test_cosim_random_bodies(cosim, kind, step, body):
    _check(*cosim, _cosim_state, "pomsrl/fuzz/0/action", _header(kind, 1, step) + body, "cosim random body")


@FUZZ
@given(data=st.data())
def test_cosim_mutated_requests(cosim, data):
    service, loop = cosim
    payload = data.draw(mutated(_valid_requests(service)))
    _check(service, loop, _cosim_state, "pomsrl/fuzz/0/action", payload, "cosim mutated")


@FUZZ
@given(overrides=st.dictionaries(st.sampled_from(["ego.v0", "front.x0", "ego.x", "x", "ego.length"]), json_values))
def test_cosim_hostile_overrides(cosim, overrides):
    service, loop = cosim
    text = json.dumps(overrides, allow_nan=True).encode()
    _check(service, loop, _cosim_state, "pomsrl/fuzz/0/action", _header(1, 5) + bytes(9) + text, "cosim overrides")


@FUZZ
@given(values=st.lists(st.floats() | st.sampled_from([math.inf, -math.inf, math.nan]), min_size=0, max_size=3))
def test_cosim_hostile_actions(cosim, values):
    service, loop = cosim
    if not service.running:
        service.handle("pomsrl/fuzz/0/action", protocol.encode(protocol.Reset(21, 2)))
    message = protocol.Action(service.episode or 0, service.sim.step_index + 1, tuple(values))
    _check(service, loop, _cosim_state, "pomsrl/fuzz/0/action", protocol.encode(message), "cosim actions")


def _monitor_valid(service: MonitorService) -> list[bytes]:
    names = tuple(service.measured)
    start = protocol.EpisodeStart(4, 0.0, tuple(10.0 + i for i in range(len(names))), names, 0.1, 300)
    state = service.episodes.get(("fuzz", "0"))
    step = protocol.StepResult(4, state.next_step if state else 1, 0.1, protocol.Status.RUNNING, start.signals)
    batch = protocol.BatchStep(
        2, 0, np.zeros(1, dtype=np.uint8), np.array([start.signals]), {"signals": list(names), "dt": 0.1}
    )
    return [protocol.encode(start), protocol.encode(step), protocol.encode(batch)]


@FUZZ
@given(data=st.binary(max_size=64))
def test_monitor_random_bytes(monitor, data):
    _check(*monitor, _monitor_state, "pomsrl/fuzz/0/signals", data, "monitor random bytes")


@FUZZ
@given(data=st.data())
def test_monitor_mutated_messages(monitor, data):
    service, loop = monitor
    if ("fuzz", "0") not in service.episodes:
        service.handle("pomsrl/fuzz/0/signals", _monitor_valid(service)[0])
    payload = data.draw(mutated(_monitor_valid(service)))
    _check(service, loop, _monitor_state, "pomsrl/fuzz/0/signals", payload, "monitor mutated")


@FUZZ
@given(
    dt=st.floats() | st.sampled_from([0.1, 0.05, 2e-7, 1e-300, 0.0, -0.1, 0.3]),
    signals=st.lists(st.floats(), min_size=6, max_size=6),
    steps=st.integers(-5, 10**6),
)
# A start refused for its first sample at a dt the pool has no state for: the state built for it
# must not stay behind (found by this test in CI: the memory count grew by one monitor).
@example(dt=0.025, signals=[math.nan, 1.0, 1.0, 1.0, 1.0, 1.0], steps=10)
def test_monitor_hostile_episode_starts(monitor, dt, signals, steps):
    service, loop = monitor
    names = list(service.measured)
    assert len(names) == len(signals)
    meta = json.dumps({"signals": names, "dt": dt, "steps": steps}).encode()
    body = struct.pack("<dH", 0.0, len(names)) + struct.pack(f"<{len(names)}d", *signals) + meta
    _check(service, loop, _monitor_state, "pomsrl/fuzz/0/signals", _header(3, 8) + body, "monitor starts")


@FUZZ
@given(data=st.binary(max_size=64))
def test_every_decoder_raises_only_protocol_errors(data):
    """The agent's side decodes with the same function: anything else than a ProtocolError is a bug."""
    for payload in (data, _header(data[0] % 12 if data else 1) + data):
        try:
            protocol.decode(payload)
        except ProtocolError:
            OUTCOMES["decode: ProtocolError"] += 1
        else:
            OUTCOMES["decode: decoded"] += 1
