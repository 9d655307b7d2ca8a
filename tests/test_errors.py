"""The one message for unknown keys (pomsrl.errors.check_known_keys): every key named, where, the
valid ones and the close matches, raised as the caller's error type."""

import pytest

from pomsrl.errors import PomsrlError, check_known_keys


class TableError(PomsrlError):
    pass


def test_known_keys_pass():
    check_known_keys({"dt": 0.1, "stop_time": 3.0}, ["dt", "stop_time", "order"], "in [simulation]", TableError)


def test_an_unknown_key_is_named_with_the_valid_ones_and_the_close_one():
    with pytest.raises(TableError) as error:
        check_known_keys({"dt": 0.1, "stop_tme": 3.0}, ["dt", "stop_time"], "in [simulation]", TableError)
    assert str(error.value) == (
        "unknown key(s) stop_tme in [simulation]; valid keys: dt, stop_time; did you mean 'stop_time'?"
    )


def test_several_unknown_keys_are_named_at_once_each_with_its_match():
    with pytest.raises(TableError) as error:
        check_known_keys(["zeta", "sead", "hiden"], ["seed", "hidden", "eta"], "", TableError, what="config key")
    assert str(error.value) == (
        "unknown config key(s) hiden, sead, zeta; valid keys: seed, hidden, eta; "
        "did you mean 'hidden' for hiden, 'seed' for sead, 'eta' for zeta?"
    )


def test_no_close_match_no_guess():
    with pytest.raises(ValueError, match=r"^unknown option\(s\) colour of reward 'paper'; valid options: v_max$"):
        check_known_keys(["colour"], ["v_max"], "of reward 'paper'", ValueError, what="option")
