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


@pytest.mark.parametrize(
    ("argv", "flag"),
    [
        (["train", "--seed", "-3"], "--seed"),
        (["train", "--seed", "1e23"], "--seed"),
        (["evaluate", "--episodes", "-1"], "--episodes"),
        (["evaluate", "--episodes", "0"], "--episodes"),
        (["demo", "--episodes", "0"], "--episodes"),
        (["simulate", "--step-timeout", "nan"], "--step-timeout"),
        (["cosim", "serve", "--step-timeout", "-1"], "--step-timeout"),
        (["monitor", "serve", "--max-state-mb", "nan"], "--max-state-mb"),
        (["monitor", "serve", "--max-workers", "0"], "--max-workers"),
        (["monitor", "serve", "--lifetime", "-5"], "--lifetime"),
        (["monitor", "serve", "--lifetime", "nan"], "--lifetime"),
        (["monitor", "serve", "--inject-stale", "2"], "--inject-stale"),
        (["router", "--lifetime", "0"], "--lifetime"),
        (["experiment", "compare", "--seeds-per-process", "0"], "--seeds-per-process"),
        (["spec", "eval", "default", "t.csv", "--lead-time", "0"], "--lead-time"),
    ],
)
def test_the_commands_refuse_bad_numbers_in_one_line_before_any_work(argv, flag, capsys):
    from pomsrl.app.cli import main

    with pytest.raises(SystemExit) as exit_:
        main(argv)
    assert exit_.value.code == 2
    error = capsys.readouterr().err.strip().splitlines()
    assert f"error: argument {flag}: expected" in error[-1] and "Traceback" not in "\n".join(error)
