"""Property-based: whatever a user writes in a scenario expression, a training config or a trace,
pomsrl answers with a value or one of its own errors in one line, never another exception.

Run with ``pytest -s`` to see how often each outcome came up."""

from __future__ import annotations

import math
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pomsrl.agents.config import AgentConfig, ReplayConfig, RunConfig, TrainConfig, config_from_dict
from pomsrl.agents.errors import AgentConfigError
from pomsrl.cosim.errors import ScenarioError
from pomsrl.cosim.expressions import FUNCTIONS, compile_tuple, parse_expression
from pomsrl.errors import PomsrlError
from pomsrl.monitor.traces import load_trace

SETTINGS = settings(
    max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def _report(name: str, outcomes: Counter) -> None:
    print(f"\n{name}: " + ", ".join(f"{kind} {count}" for kind, count in sorted(outcomes.items())))


def _one_line_error(error: PomsrlError) -> None:
    first = str(error).splitlines()[0]
    assert first and "Traceback" not in str(error)


# -- scenario expressions ----------------------------------------------------------------------

_ATOMS = st.sampled_from(["a.x", "a.y", "0", "1", "2.5", "1e308", "1e999", "-3", "0.5", "x", "10**400"])
_EXPRESSIONS = st.recursive(
    _ATOMS,
    lambda inner: st.one_of(
        st.tuples(inner, st.sampled_from(["+", "-", "*", "/", "**", "%", "<", "and"]), inner).map(
            lambda t: f"({t[0]} {t[1]} {t[2]})"
        ),
        st.tuples(st.sampled_from(["-", "+", "not ", "~"]), inner).map(lambda t: f"{t[0]}{t[1]}"),
        st.tuples(st.sampled_from([*FUNCTIONS, "pow", "eval"]), st.lists(inner, max_size=4)).map(
            lambda t: f"{t[0]}({', '.join(t[1])})"
        ),
    ),
    max_leaves=12,
)
_EXPRESSION_OUTCOMES: Counter = Counter()


@SETTINGS
@given(text=st.one_of(_EXPRESSIONS, st.text(max_size=40)), x=st.floats(), y=st.floats())
def test_any_expression_is_a_number_a_scenario_error_or_an_arithmetic_error(text, x, y):
    try:
        expression = parse_expression(text, where="[signals] s")
    except ScenarioError as error:
        _one_line_error(error)
        _EXPRESSION_OUTCOMES["refused when read"] += 1
        return
    slots = {ref: index for index, ref in enumerate(expression.references)}
    function = compile_tuple([expression.source(slots)], "signal")
    values = [x if ref.variable == "x" else y for ref in expression.references]
    try:
        (value,) = function(values)
    except (ArithmeticError, ValueError):  # what the master turns into NonFiniteSignal, naming the expression
        _EXPRESSION_OUTCOMES["arithmetic error at a step"] += 1
        return
    assert isinstance(value, float | int) and not isinstance(value, complex)
    _EXPRESSION_OUTCOMES["finite" if math.isfinite(value) else "non-finite (refused by the master)"] += 1


@pytest.fixture(scope="module", autouse=True)
def _print_outcomes():
    yield
    for name, outcomes in (
        ("scenario expressions", _EXPRESSION_OUTCOMES),
        ("scenario files", _FILE_OUTCOMES),
        ("training configs", _CONFIG_OUTCOMES),
        ("traces", _TRACE_OUTCOMES),
    ):
        if outcomes:
            _report(name, outcomes)


# -- scenario files ----------------------------------------------------------------------------

_FILE_OUTCOMES: Counter = Counter()
_HEADER = '[simulation]\ndt = 0.1\nstop_time = 1.0\n[instances.a]\nfmu = "pomsrl:Vehicle.fmu"\n[signals]\ns = '


@SETTINGS
@given(
    body=st.one_of(
        st.binary(max_size=200),
        st.text(max_size=60).map(lambda t: (_HEADER + repr(t)).encode("utf-8")),
        st.text(max_size=60).map(lambda t: t.encode("utf-16")),
        _EXPRESSIONS.map(lambda e: (_HEADER + f'"{e}"\n').encode()),
    )
)
def test_any_scenario_file_is_a_scenario_or_a_scenario_error(body):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "s.toml"
        path.write_bytes(body)
        try:
            load_scenario_checked(path)
        except ScenarioError as error:
            _one_line_error(error)
            _FILE_OUTCOMES[f"refused: {_kind(str(error))}"] += 1
            return
    _FILE_OUTCOMES["read"] += 1


def load_scenario_checked(path: Path) -> None:
    from pomsrl.cosim.scenario import load_scenario

    load_scenario(path)


def _kind(message: str) -> str:
    for word in ("UTF-16", "binary", "not UTF-8", "malformed TOML", "expression", "bare name", "number"):
        if word in message:
            return word
    return "other"


# -- training configs --------------------------------------------------------------------------

_CONFIG_OUTCOMES: Counter = Counter()
_NUMBERS = st.one_of(
    st.integers(min_value=-(2**63), max_value=2**63 - 1),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, 1, -1, 10**9, 10**6, 0.0, -0.0, 1e6, 1e-300]),
)
_NUMERIC_KEYS = [
    (section, field.name)
    for section, cls in (("agent", AgentConfig), ("replay", ReplayConfig), ("train", TrainConfig), ("", RunConfig))
    for field in cls.__dataclass_fields__.values()
    if field.type in ("int", "float")
]


@SETTINGS
@given(changes=st.lists(st.tuples(st.sampled_from(_NUMERIC_KEYS), _NUMBERS), min_size=1, max_size=3))
def test_any_numeric_config_value_is_a_checked_config_or_a_config_error(changes):
    values: dict = {"env": {"id": "Pendulum-v1"}}
    for (section, key), value in changes:
        (values.setdefault(section, {}) if section else values)[key] = value
    try:
        cfg = config_from_dict(values)
    except AgentConfigError as error:
        _one_line_error(error)
        _CONFIG_OUTCOMES["refused"] += 1
        return
    for section in (cfg, cfg.agent, cfg.replay, cfg.train):
        for name in section.__dataclass_fields__:
            value = getattr(section, name)
            assert not isinstance(value, float) or math.isfinite(value), (name, value)
    assert cfg.seed >= 0 and cfg.agent.actor_lr > 0 and cfg.agent.ou_dt > 0 and cfg.replay.eps >= 0
    assert cfg.agent.batch_size <= cfg.replay.capacity and 1 <= cfg.train.torch_threads <= 256
    _CONFIG_OUTCOMES["accepted"] += 1


# -- traces ------------------------------------------------------------------------------------

_TRACE_OUTCOMES: Counter = Counter()
_CELLS = st.one_of(
    st.floats(allow_nan=False).map(repr),
    st.sampled_from(["", "inf", "-inf", "1e400", "nan", "x", " 1 ", "1,2", '"3"']),
    st.text(max_size=4),
)


@SETTINGS
@given(
    header=st.lists(st.text(max_size=5), min_size=0, max_size=5),
    rows=st.lists(st.lists(_CELLS, max_size=6), max_size=5),
    raw=st.binary(max_size=100),
    kind=st.sampled_from(["csv", "raw", "npz"]),
    lengths=st.lists(st.integers(0, 4), min_size=1, max_size=3),
    dtype=st.sampled_from([float, int, bool, object, str, complex]),
)
def test_any_trace_file_is_columns_of_one_length_or_a_signal_error(header, rows, raw, kind, lengths, dtype):
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / f"trace.{'npz' if kind == 'npz' else 'csv'}"
        if kind == "csv":
            path.write_text("\n".join(",".join(row) for row in [header, *rows]))
        elif kind == "raw":
            path.write_bytes(raw)
        else:
            arrays = {f"s{i}": np.ones(n).astype(dtype) for i, n in enumerate(lengths)}
            np.savez(path, **arrays)  # type: ignore[arg-type]
        try:
            trace = load_trace(path)
        except PomsrlError as error:
            _one_line_error(error)
            _TRACE_OUTCOMES[f"{kind} refused"] += 1
            return
    assert len({len(column) for column in trace.values()}) <= 1
    assert all(column.dtype == np.float64 and column.ndim == 1 for column in trace.values())
    _TRACE_OUTCOMES[f"{kind} read"] += 1


# -- command-line numbers ----------------------------------------------------------------------

NUMBER_FLAGS = {
    ("train", "--seed"): lambda v: isinstance(v, int) and v >= 0,
    ("evaluate", "--episodes"): lambda v: isinstance(v, int) and v >= 1,
    ("simulate", "--step-timeout"): lambda v: math.isfinite(v) and v >= 0,
    ("monitor serve", "--lifetime"): lambda v: math.isfinite(v) and v > 0,
    ("monitor serve", "--inject-stale"): lambda v: 0 <= v <= 1,
    ("experiment compare", "--seeds-per-process"): lambda v: isinstance(v, int) and v >= 1,
}
_NUMBER_OUTCOMES: Counter = Counter()


@SETTINGS
@given(
    flag=st.sampled_from(sorted(NUMBER_FLAGS)),
    text=st.one_of(
        st.integers(-(2**70), 2**70).map(str),
        st.floats(allow_nan=True, allow_infinity=True).map(repr),
        st.text(max_size=12),
    ),
)
def test_number_flags_take_a_valid_value_or_refuse_it_in_one_line(flag, text, capsys) -> None:
    from pomsrl.app.cli import build_parser

    command, option = flag
    try:
        args = build_parser().parse_args([*command.split(), f"{option}={text}"])
    except SystemExit as exit_:
        error = capsys.readouterr().err.strip().splitlines()
        assert exit_.code == 2 and f"error: argument {option}:" in error[-1], error
        _NUMBER_OUTCOMES["refused"] += 1
        return
    assert NUMBER_FLAGS[flag](getattr(args, option.lstrip("-").replace("-", "_")))
    _NUMBER_OUTCOMES["accepted"] += 1


def test_number_flag_outcomes_report() -> None:
    _report("command-line numbers", _NUMBER_OUTCOMES)
