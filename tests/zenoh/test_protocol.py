"""The wire format: exact round trips, documented sizes, and specific errors for bad bytes."""

from __future__ import annotations

import contextlib
import math
import struct

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from pomsrl.transport import protocol
from pomsrl.transport.errors import ProtocolError

floats = st.floats(allow_nan=False)
ids = st.integers(0, 2**32 - 1)


@given(ids, ids, st.lists(st.floats(allow_nan=False), max_size=40))
def test_step_results_round_trip_bit_for_bit(episode, step, values):
    message = protocol.StepResult(
        episode, step, 0.1 * step, protocol.Status.TERMINATED, tuple(values), "collision_front"
    )
    assert protocol.decode(protocol.encode(message)) == message


@given(ids, ids, st.lists(floats, max_size=8), floats)
def test_actions_and_robustness_round_trip(episode, step, values, rho):
    for message in (protocol.Action(episode, step, tuple(values)), protocol.Robustness(episode, step, rho)):
        assert protocol.decode(protocol.encode(message)) == message


def test_reset_episode_start_and_error_round_trip():
    messages = [
        protocol.Reset(7, None),
        protocol.Reset(8, -12345, {"ego.v0": 12.5, "front.profile": 2}),
        protocol.EpisodeStart(9, 0.0, (1.0, -2.0), ("d_f", "v"), 0.1, 300),
        protocol.Error(9, 4, protocol.Source.MONITOR, "monitor: step 4 out of order"),
    ]
    for message in messages:
        assert protocol.decode(protocol.encode(message)) == message


def test_nan_crosses_as_nan():
    decoded = protocol.decode(protocol.encode(protocol.Robustness(1, 2, math.nan)))
    assert math.isnan(decoded.rho)


def test_sizes_match_the_documented_layout():
    # header 12 bytes; ACTION: count u16 + doubles; STEP: time f64, status u8, count u16, doubles, text
    assert len(protocol.encode(protocol.Action(1, 1, (0.0, 0.0)))) == 12 + 2 + 16
    assert len(protocol.encode(protocol.StepResult(1, 1, 0.1, protocol.Status.RUNNING, (0.0,) * 11))) == 12 + 11 + 88
    assert len(protocol.encode(protocol.Robustness(1, 1, 0.0))) == 20
    header = protocol.encode(protocol.Robustness(0x01020304, 0x0A0B0C0D, 0.5))[:12]
    assert header == b"PS\x01\x05" + struct.pack("<II", 0x01020304, 0x0A0B0C0D)


@pytest.mark.parametrize(
    ("data", "message"),
    [
        (b"PS\x01", "truncated message: 3 bytes, the header alone has 12"),
        (b"XX\x01\x05" + bytes(8) + bytes(8), "byte 0: magic is b'XX', expected b'PS' (not a pomsrl message)"),
        (b"PS\x02\x05" + bytes(8) + bytes(8), "byte 2: protocol version 2, this process speaks 1"),
        (b"PS\x01\x63" + bytes(8), "byte 3: unknown message kind 99; known: 1 RESET"),
        (
            b"PS\x01\x05" + bytes(8) + bytes(4),
            "ROBUSTNESS message, byte 12: truncated: field(s) rho need 8 bytes, 4 left",
        ),
        (
            b"PS\x01\x02" + bytes(8) + b"\x03\x00" + bytes(16),
            "ACTION message, byte 14: truncated: field(s) actions (3 doubles)",
        ),
        (b"PS\x01\x05" + bytes(8) + bytes(9), "ROBUSTNESS message, byte 20: 1 unexpected trailing byte(s)"),
        (b"PS\x01\x04" + bytes(8) + struct.pack("<dBH", 0.0, 9, 0), "STEP message, byte 20: unknown status 9"),
        (
            b"PS\x01\x01" + bytes(8) + struct.pack("<Bq", 1, 3) + b"[1]",
            "RESET message, byte 24: overrides must be a JSON object",
        ),
        (b"PS\x01\x06" + bytes(8) + b"\x02\xff", "ERROR message, byte 13: text is not UTF-8"),
    ],
)
def test_bad_bytes_are_refused_with_field_and_offset(data, message):
    with pytest.raises(ProtocolError) as error:
        protocol.decode(data)
    assert message in str(error.value)


def test_episode_start_metadata_must_name_every_signal():
    good = protocol.encode(protocol.EpisodeStart(1, 0.0, (1.0, 2.0), ("a", "b"), 0.1, 10))
    bad = good.replace(b'"signals":["a","b"]', b'"signals":["a"]')
    with pytest.raises(ProtocolError, match=r"metadata 'signals' must list 2 names .*got \['a'\]"):
        protocol.decode(bad)


VALID = [
    protocol.encode(protocol.Reset(8, -12345, {"ego.v0": 12.5})),
    protocol.encode(protocol.Action(1, 2, (0.5, -0.5))),
    protocol.encode(protocol.EpisodeStart(9, 0.0, (1.0, -2.0), ("d_f", "v"), 0.1, 300)),
    protocol.encode(protocol.StepResult(1, 2, 0.2, protocol.Status.FAILED, (), '{"instance": "ego"}')),
    protocol.encode(protocol.Robustness(1, 2, 0.25)),
    protocol.encode(protocol.Error(1, 2, protocol.Source.COSIM, "x")),
    protocol.encode(protocol.BatchReset(3, (1, 2))),
    protocol.encode(protocol.BatchAction(3, 1, np.zeros((2, 2)))),
    protocol.encode(
        protocol.BatchStep(3, 0, np.zeros(2, dtype=np.uint8), np.ones((2, 3)), {"signals": ["a", "b", "c"]})
    ),
    protocol.encode(protocol.BatchRobustness(3, 1, np.ones(2))),
]


@given(st.binary(max_size=64))
def test_random_bytes_decode_or_raise_protocol_error_only(data):
    with contextlib.suppress(ProtocolError):
        protocol.decode(data)


@given(st.sampled_from(VALID), st.integers(0, 200), st.integers(0, 255), st.integers(0, 40))
def test_corrupted_or_truncated_messages_decode_or_raise_protocol_error_only(data, position, value, cut):
    corrupted = bytearray(data)
    corrupted[position % len(corrupted)] = value
    for candidate in (bytes(corrupted), data[: max(0, len(data) - cut)]):
        with contextlib.suppress(ProtocolError):
            protocol.decode(candidate)


def test_monitor_descriptions_match_however_the_limits_are_spelled():
    from pomsrl.carfollowing import DEFAULT_SCENARIO, DEFAULT_SPEC
    from pomsrl.carfollowing.safety import SafeDistanceError, SafeDistanceParams, safe_distance_signals
    from pomsrl.cosim.scenario import load_scenario
    from pomsrl.monitor.service import describe_monitor

    scenario = load_scenario(DEFAULT_SCENARIO)

    def described(**overrides: float) -> dict:
        return describe_monitor(
            DEFAULT_SPEC, safe_distance_signals(SafeDistanceParams.from_scenario(scenario, overrides))
        )

    assert described() == described(b_ego_min=8.0)
    assert described() != described(t_react=0.5)
    with pytest.raises(SafeDistanceError, match=r"unknown key\(s\) foo in "):
        described(foo=1.0)
