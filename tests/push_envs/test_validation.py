"""The shared parameter checks: what they accept, what they refuse, and what they say."""

from __future__ import annotations

import numpy as np
import pytest

from push_envs.validation import check_choice, check_scalar


@pytest.mark.parametrize(
    ("value", "kwargs", "expected"),
    [
        (3, {"target_type": int, "min_val": 1}, 3),
        (np.int64(3), {"target_type": int, "min_val": 1}, 3),
        (1, {"target_type": int, "min_val": 1}, 1),  # closed boundary
        (0.5, {"target_type": float, "min_val": 0.0, "max_val": 1.0}, 0.5),
        (2, {"target_type": float}, 2.0),  # an integer is a real number
        (None, {"target_type": float, "allow_none": True}, None),
    ],
)
def test_accepts_and_returns_plain_numbers(value, kwargs, expected):
    out = check_scalar(value, "p", **kwargs)
    assert out == expected and type(out) is type(expected)


@pytest.mark.parametrize(
    ("value", "kwargs", "message"),
    [
        (0, {"target_type": int, "min_val": 1}, r"p must be an integer in \[1, inf\), got 0"),
        (1.5, {"target_type": int}, "p must be an integer, got 1.5"),
        (True, {"target_type": int}, "p must be an integer, got True"),
        (True, {"target_type": float}, "p must be a number, got True"),
        ("1", {"target_type": float}, "p must be a number, got '1'"),
        (None, {"target_type": float}, "p must be a number, got None"),
        (float("nan"), {"target_type": float}, "p must be finite"),
        (float("inf"), {"target_type": float, "min_val": 0.0}, "p must be finite"),
        (
            0.0,
            {"target_type": float, "min_val": 0.0, "include_boundaries": "neither"},
            r"p must be a number in \(0, inf\), got 0.0",
        ),
        (
            1.0,
            {"target_type": float, "max_val": 1.0, "include_boundaries": "left"},
            r"p must be a number in \(-inf, 1\), got 1.0",
        ),
        (
            -1,
            {"target_type": float, "min_val": 0.0, "allow_none": True},
            r"p must be a number or None in \[0, inf\), got -1",
        ),
    ],
)
def test_refuses_with_a_message_that_names_the_parameter(value, kwargs, message):
    with pytest.raises(ValueError, match=message):
        check_scalar(value, "p", **kwargs)


def test_choice_lists_the_valid_values():
    assert check_choice("a", "mode", ("a", "b")) == "a"
    with pytest.raises(ValueError, match=r"mode must be one of \['a', 'b'\], got 'c'"):
        check_choice("c", "mode", ("a", "b"))
    with pytest.raises(ValueError, match="mode must be one of"):
        check_choice(["a"], "mode", ("a", "b"))
