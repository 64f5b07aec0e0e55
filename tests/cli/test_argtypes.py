"""The CLI's argument types and --scheduler check follow overseg.validation: the same values
pass, and the message is the vocabulary's, with the text as typed."""

from __future__ import annotations

import argparse

import pytest
from overseg import validation
from overseg.cli import CliError, argtypes, check_scheduler
from overseg.errors import InputError

CASES = {
    argtypes.positive_int: (int, lambda v: validation.check_count(v, "n")),
    argtypes.nonneg_int: (int, lambda v: validation.check_count(v, "n", minimum=0)),
    argtypes.positive_float: (float, lambda v: validation.check_positive(v, "n")),
    argtypes.nonneg_float: (float, lambda v: validation.check_nonnegative(v, "n")),
}
TEXTS = ["0", "1", "-1", "7", "2.5", "0.0", "1e-3", "-0.5", "inf", "-inf", "nan", "abc", ""]


def _accepts(fn, text):
    try:
        return True, fn(text)
    except (argparse.ArgumentTypeError, InputError, ValueError):
        return False, None


@pytest.mark.parametrize("convert", list(CASES), ids=lambda f: f.__name__)
def test_argument_types_accept_what_validation_accepts(convert):
    kind, rule = CASES[convert]
    for text in TEXTS:
        ok, got = _accepts(convert, text)
        try:
            want_ok, want = True, rule(kind(text))
        except (InputError, ValueError):
            want_ok, want = False, None
        assert ok == want_ok, (convert.__name__, text)
        if ok:
            assert got == want and type(got) is type(want)


def test_argument_type_message_names_the_rule_and_the_text():
    with pytest.raises(argparse.ArgumentTypeError, match=r"expected a positive integer, got '-3'"):
        argtypes.positive_int("-3")
    with pytest.raises(argparse.ArgumentTypeError, match=r"positive finite number, got 'inf'"):
        argtypes.positive_float("inf")


@pytest.mark.parametrize("value", ["serial", "processes", "dask", "tcp://h:8786", "h:8786",
                                   "tls://10.0.0.1:1", "tcp://[::1]:8786", "inproc://x",
                                   "tcp://h", "tcp://h:0", "h:99999", "bogus", " dask "])
def test_scheduler_check_is_the_vocabulary_one(value):
    try:
        want = validation.check_scheduler_address(value, "--scheduler",
                                                  words=validation.SCHEDULER_WORDS)
    except InputError as exc:
        with pytest.raises(CliError) as err:
            check_scheduler(value)
        assert str(err.value) == str(exc)
    else:
        assert check_scheduler(value) == want
    assert check_scheduler(None) is None
