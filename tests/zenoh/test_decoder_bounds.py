"""The protocol decoders bound the depth and size of a message's JSON before parsing it.

Before: a RESET or an EPISODE_START whose JSON nested 5 000 arrays made Python's parser recurse
until RecursionError, and both services replied ``internal error RecursionError ... (a bug:
please report it)``; a 5 000-digit integer raised ValueError the same way. Now every input of
every decoder is either decoded (and the decoded values are the JSON's) or refused with a
one-line :class:`ProtocolError` naming the field. The property test covers the decoders; the
real cosim and monitor processes are checked with the deep messages themselves. ``pytest -s``
prints the count of each outcome.
"""

from __future__ import annotations

import collections
import json
import struct
import threading
import time

import pytest
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from pomsrl.transport import protocol
from pomsrl.transport.errors import ProtocolError
from pomsrl.transport.keys import Keys
from pomsrl.transport.session import ZenohSettings, open_session

OUTCOMES: collections.Counter = collections.Counter()
PROPERTY = settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck), database=None)
NAMES = ("d_b", "d_f", "lat_offset", "v", "v_b", "v_f")

_json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=6), inner, max_size=3),
    max_leaves=12,
)
_deep = st.builds(
    lambda depth, opener, closed: (
        opener * depth
        + ("1" if opener == "[" else '"x":1')
        + ("]" if opener == "[" else "}") * (depth if closed else 0)
    ),
    st.integers(1, 20_000),
    st.sampled_from(["[", '{"a":']),
    st.booleans(),
).map(lambda text: text.replace('{"a":', '{"a":', 1))
_texts = st.one_of(
    _json_values.map(json.dumps),
    _deep,
    _deep.map(lambda inner: '{"x": ' + inner + "}"),
    st.integers(1, 20_000).map(lambda digits: '{"ego.v0": ' + "9" * digits + "}"),
    st.text(max_size=64),
    st.builds(
        lambda names, dt: json.dumps({"signals": names, "dt": dt, "steps": 10}), st.just(list(NAMES)), _json_values
    ),
)


def _reset(text: str) -> bytes:
    return protocol.encode(protocol.Reset(3, 1)) + text.encode()


def _episode_start(text: str) -> bytes:
    head = protocol.HEADER.pack(protocol.MAGIC, protocol.PROTOCOL_VERSION, protocol.Kind.EPISODE_START, 3, 0)
    return (
        head + struct.pack("<dH", 0.0, len(NAMES)) + struct.pack(f"<{len(NAMES)}d", *range(len(NAMES))) + text.encode()
    )


def _batch_start(text: str) -> bytes:
    head = protocol.HEADER.pack(protocol.MAGIC, protocol.PROTOCOL_VERSION, protocol.Kind.BATCH_STEP, 3, 0)
    return head + struct.pack("<HH", 1, 1) + bytes([0]) + struct.pack("<d", 1.0) + text.encode()


def _check(kind: str, data: bytes, text: str) -> None:
    """Decoded with the JSON's own values, or refused in one line; never another exception."""
    try:
        message = protocol.decode(data)
    except ProtocolError as error:
        assert "\n" not in str(error) and len(str(error)) < 1000, str(error)[:2000]
        OUTCOMES[f"{kind}: refused"] += 1
        return
    OUTCOMES[f"{kind}: decoded"] += 1
    parsed = json.loads(text) if text else {}
    if isinstance(message, protocol.Reset):
        assert message.overrides == parsed
    elif isinstance(message, protocol.EpisodeStart):
        assert list(message.signal_names) == parsed["signals"] and message.dt == parsed["dt"]
    else:
        assert isinstance(message, protocol.BatchStep) and dict(message.metadata) == parsed


@PROPERTY
@given(text=_texts)
@example(text="[" * 5000 + "]" * 5000)
@example(text='{"a": ' + "[" * 5000 + "]" * 5000 + "}")
@example(text='{"signals": ' + "[" * 5000 + "]" * 5000 + ', "dt": 0.1, "steps": 10}')
@example(text='{"ego.v0": 1' + "0" * 5000 + "}")
@example(text='{"ego.v0": 1, "s": "[[[[[[[[[[[[\\"[[[["}')
def test_every_decoder_answers_or_refuses_in_one_line(text):
    for kind, build in (("RESET", _reset), ("EPISODE_START", _episode_start), ("BATCH_STEP", _batch_start)):
        _check(kind, build(text), text)


def test_brackets_inside_strings_do_not_count_as_nesting():
    overrides = {"a[[[[[[[[[[[[[[": 1.0, 'b"{{{{{{{{{{{{{\\': 2.0}
    message = protocol.decode(protocol.encode(protocol.Reset(1, 2, overrides)))
    assert isinstance(message, protocol.Reset) and message.overrides == overrides


def test_deep_and_huge_json_are_refused_with_their_limit():
    with pytest.raises(ProtocolError, match=f"nested deeper than {protocol.MAX_JSON_DEPTH}"):
        protocol.decode(_reset("[" * 5000 + "]" * 5000))
    with pytest.raises(ProtocolError, match=f"at most {protocol.MAX_JSON_BYTES}"):
        protocol.decode(_reset(" " * (protocol.MAX_JSON_BYTES + 1)))


DEEP = "[" * 5000 + "]" * 5000


@pytest.mark.parametrize("target", ["cosim", "monitor"])
def test_the_services_refuse_5000_nested_arrays_as_bad_input_not_a_bug(monitor, cosim, target):
    run, cosim_service = cosim
    keys = Keys(run, "0")
    errors: list[protocol.Error] = []
    arrived = threading.Event()

    def on_error(sample) -> None:
        errors.append(protocol.decode(sample.payload.to_bytes()))
        arrived.set()

    service = cosim_service if target == "cosim" else monitor
    role = "agent" if target == "cosim" else "cosim"
    payload = _reset('{"a": ' + DEEP + "}") if target == "cosim" else _episode_start('{"signals": ' + DEEP + "}")
    key = keys.action if target == "cosim" else keys.signals
    with open_session(ZenohSettings(connect=(service.endpoint,), role=role)) as session:
        subscriber = session.declare_subscriber(keys.error, on_error)
        deadline = time.monotonic() + 10
        while not arrived.is_set() and time.monotonic() < deadline:  # until link and subscription are up
            session.put(key, payload)
            arrived.wait(0.5)
        subscriber.undeclare()
    assert errors, f"the {target} never answered"
    text = errors[0].text
    print(f"{target}: {text}")
    assert "internal error" not in text and "RecursionError" not in text
    assert f"nested deeper than {protocol.MAX_JSON_DEPTH}" in text


def teardown_module() -> None:
    print("\ndecoder outcomes: " + ", ".join(f"{name} {count}" for name, count in sorted(OUTCOMES.items())))
