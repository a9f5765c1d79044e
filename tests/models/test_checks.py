"""The house's parameter checks: what passes comes back as a number, what fails names itself."""

import math

import numpy as np
import pytest
from robust_dexterity.models.checks import check_count, check_finite, check_positive, check_range


def test_good_values_come_back_as_python_numbers():
    assert check_finite("x", np.float32(-2.5)) == -2.5
    assert type(check_positive("dt", np.float64(0.01), "s")) is float
    assert check_positive("margin", 0, allow_zero=True) == 0.0
    assert check_range("beta", 1.0, 0.0, 1.0, open_low=True) == 1.0
    assert check_range("safety_factor", 1e6, 1.0, math.inf) == 1e6
    assert check_count("n", np.int64(3)) == 3


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (lambda: check_finite("x", math.nan, "m"), "x = nan must be a finite number m"),
        (lambda: check_finite("x", "1"), "x = '1' must be a number"),
        (lambda: check_finite("x", True), "x = True must be a number"),
        (lambda: check_positive("dt", 0.0, "s"), "dt = 0.0 s must be finite and > 0"),
        (lambda: check_positive("dt", math.inf, "s"), "dt = inf s must be finite and > 0"),
        (lambda: check_positive("kp", -1, allow_zero=True), "kp = -1 must be finite and >= 0"),
        # A numpy scalar prints as the number a user would type, not as np.float64(...).
        (lambda: check_positive("w", np.float64(-1.0)), "w = -1.0 must be finite and > 0"),
        (
            lambda: check_range("beta", 0.0, 0.0, 1.0, open_low=True),
            r"beta = 0.0 must lie in (0, 1]",
        ),
        (
            lambda: check_range("tilt", 2.0, -1.5, 1.5, "rad", open_low=True, open_high=True),
            "tilt = 2.0 rad must lie in (-1.5, 1.5) rad",
        ),
        (lambda: check_range("s", math.inf, 1.0, math.inf), r"s = inf must lie in [1, inf]"),
        (lambda: check_count("n", 2.0), "n = 2.0 must be an integer >= 1"),
        (lambda: check_count("n", np.int64(0)), "n = 0 must be an integer >= 1"),
        (lambda: check_count("k", -1, minimum=0), "k = -1 must be an integer >= 0"),
    ],
)
def test_bad_values_give_one_line_naming_the_value(call, message):
    with pytest.raises(ValueError) as info:
        call()
    assert str(info.value) == message


def test_a_hint_ends_the_message():
    with pytest.raises(ValueError) as info:
        check_positive("v_max", 0.0, "rad/s", hint="give one as velocity_limits={'j': v_max}")
    assert str(info.value) == (
        "v_max = 0.0 rad/s must be finite and > 0; give one as velocity_limits={'j': v_max}"
    )
