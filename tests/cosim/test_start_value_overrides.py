"""Start values from the network are checked against their variable: type, finite, min/max.

Before, a RESET's overrides reached the FMU unchecked: ``ego.v0 = 1e300`` was accepted and a
string went down to the C setter.
"""

from __future__ import annotations

import json
import struct

import pytest

from pomsrl.carfollowing.defaults import scenario_file
from pomsrl.cosim.errors import ScenarioError
from pomsrl.cosim.master import CoSimulation
from pomsrl.cosim.scenario import load_scenario
from pomsrl.transport import protocol
from pomsrl.transport.errors import ProtocolError


@pytest.fixture(scope="module")
def sim():
    with CoSimulation(load_scenario(scenario_file("car_following"))) as simulation:
        yield simulation


@pytest.mark.parametrize(
    ("value", "message"),
    [
        (1e300, "1e+300 lies outside [0.0, 100.0], the range the FMU declares (min/max)"),
        (-1.0, "-1.0 lies outside [0.0, 100.0]"),
        ("fast", "a Real takes a number, got 'fast'"),
        (True, "a Real takes a number, got True"),
        (float("nan"), "the value nan is not finite"),
        (10**400, "the value is beyond 1e308"),
    ],
)
def test_an_override_outside_its_variable_is_refused_naming_it(sim, value, message):
    with pytest.raises(ScenarioError, match=r"start value override ego.v0 = .* refused: ") as caught:
        sim.start_values(1, {"ego.v0": value})
    assert message in str(caught.value)


def test_an_override_within_the_declared_range_is_applied(sim):
    assert sim.reset(1, {"ego.v0": 15.0})[sim.signal_names.index("v")] == 15.0


def _reset(text: str) -> bytes:
    return struct.pack("<2sBBII", b"PS", 1, 1, 3, 0) + struct.pack("<Bq", 1, 5) + text.encode()


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ('{"ego.v0": "fast"}', "'ego.v0' = 'fast' is not a finite number or a boolean"),
        ('{"ego.v0": 1e400}', "'ego.v0' = inf is not a finite number"),
        ('{"ego.v0": NaN}', "'ego.v0' = nan is not a finite number"),
        ('{"ego.v0": [1]}', "'ego.v0' = [1] is not a finite number"),
        (json.dumps({f"ego.p{i}": 1.0 for i in range(300)}), "overrides: 300 entries, at most 256"),
    ],
)
def test_a_reset_with_hostile_overrides_does_not_decode(text, message):
    with pytest.raises(ProtocolError, match="RESET message") as caught:
        protocol.decode(_reset(text))
    assert message in str(caught.value)
