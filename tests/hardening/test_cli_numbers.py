"""The argparse types of pomsrl.app.numbers: each bad value becomes argparse's one-line usage error."""

import argparse

import pytest

from pomsrl.app import numbers


@pytest.mark.parametrize(
    ("kind", "good", "bad"),
    [
        (numbers.positive_int, {"1": 1, "40": 40}, ["0", "-1", "1.5", "x", "1e3"]),
        (numbers.non_negative_int, {"0": 0, "7": 7}, ["-1", "nan"]),
        (numbers.seed, {"0": 0, str(2**63 - 1): 2**63 - 1}, ["-3", "1e23", str(2**63)]),
        (numbers.finite_float, {"-1.5": -1.5, "0": 0.0}, ["nan", "inf", "-inf", "x"]),
        (numbers.non_negative_float, {"0": 0.0, "2.5": 2.5}, ["-1", "nan", "inf"]),
        (numbers.positive_float, {"0.1": 0.1}, ["0", "-5", "nan"]),
        (numbers.fraction, {"0": 0.0, "1": 1.0, "0.3": 0.3}, ["2", "-0.1", "nan"]),
    ],
)
def test_flag_types_accept_their_range_and_refuse_the_rest(kind, good, bad, capsys):
    parser = argparse.ArgumentParser(prog="pomsrl x")
    parser.add_argument("--value", type=kind)
    for text, value in good.items():
        assert parser.parse_args(["--value", text]).value == value
    for text in bad:
        with pytest.raises(SystemExit) as exit_:
            parser.parse_args([f"--value={text}"])
        assert exit_.value.code == 2
        error = capsys.readouterr().err.strip().splitlines()[-1]
        assert error.startswith("pomsrl x: error: argument --value: expected"), error
