"""The one rule "a whole number of physics steps" (:mod:`ftc.control.timing`) and its users.

Reference: exact rational arithmetic on the decimal texts (``fractions.Fraction``) decides
whether a period or a delay is a whole number of physics steps, and how many; the float
quotients the code sees carry round-off (``0.35 / 0.05`` is ``6.999999999999999``). The
scenario reader and the sampled-data certificate's :class:`ftc.synthesis.sampled.Timing`
must accept and refuse the same values, each with its own error text, and give the
engine the same timing in steps.
"""

from __future__ import annotations

from fractions import Fraction

import pytest

from ftc import FTCError
from ftc.config.scenario import parse_scenario
from ftc.control.timing import Timing, whole_steps
from ftc.synthesis import sampled


def exact_steps(num: str, den: str, times: int = 1) -> int | None:
    """``num / den x times`` when it is an integer in exact arithmetic, else None."""
    r = Fraction(num) / Fraction(den) * times
    return int(r) if r.denominator == 1 else None


#: (period [s], dt [s]) as decimal texts: whole, whole with float round-off, not whole.
PERIODS = [
    ("0.005", "0.001"),
    ("0.001", "0.001"),
    ("0.01", "0.001"),
    ("0.123", "0.001"),
    ("0.35", "0.05"),
    ("0.3", "0.1"),
    ("0.7", "0.1"),
    ("0.0015", "0.001"),
    ("0.0105", "0.001"),
    ("0.0025", "0.001"),
    ("0.0011", "0.001"),
    ("0.0001", "0.001"),
]

#: (delay [control periods], N): delay x N whole or not.
DELAYS = [("1.5", 10), ("1.1", 50), ("0.7", 90), ("2", 1), ("0.3", 4), ("0.25", 10), ("0.33", 3)]


@pytest.mark.parametrize(("period", "dt"), PERIODS)
def test_whole_steps_of_a_period(period, dt):
    assert whole_steps(float(period) / float(dt)) == exact_steps(period, dt)


@pytest.mark.parametrize(("delay", "n"), DELAYS)
def test_whole_steps_of_a_delay(delay, n):
    assert whole_steps(float(delay) * n) == exact_steps(delay, "1", n)


def test_round_off_cases_are_not_exact_in_float():
    """The cases above do exercise the tolerance: their float quotients are not integers."""
    assert 0.35 / 0.05 != 7 and 0.3 / 0.1 != 3 and 0.7 / 0.1 != 7
    assert 1.1 * 50 != 55 and 0.7 * 90 != 63


@pytest.mark.parametrize("x", [float("inf"), float("-inf"), float("nan")])
def test_not_finite_is_not_whole(x):
    assert whole_steps(x) is None


def test_from_seconds():
    assert Timing.from_seconds(None, 1e-3) == Timing(1, 0, 0, "rk4")
    assert Timing.from_seconds(0.35, 0.05, 1.5, 0.5, "exact") == Timing(7, 10, 4, "exact")
    assert Timing.from_seconds(0.09, 1e-3, measurement_delay=0.7) == Timing(90, 63, 0)


def scenario(controller: dict):
    return parse_scenario(
        {
            "name": "t",
            "duration": 1.0,
            "dt": 1e-3,
            "metrics": {"window_start": 0.5},
            "controller": controller,
        }
    )


@pytest.mark.parametrize(("period", "dt"), [c for c in PERIODS if c[1] == "0.001"])
def test_reader_and_certificate_agree_on_periods(period, dt):
    """Both accept exactly the periods of a whole number (>= 1) of steps; both give the
    engine the same steps; each refuses with its own text."""
    n = exact_steps(period, dt)
    if n is None:
        with pytest.raises(FTCError, match="is not an integer multiple of dt=0.001"):
            scenario({"period": float(period)})
        with pytest.raises(FTCError, match="is not a whole number of physics steps"):
            sampled.Timing(float(period), float(dt))
        return
    s = scenario({"period": float(period)})
    t = sampled.Timing(float(period), float(dt))
    assert s.timing == t.engine == Timing(n, 0, 0, "rk4")
    assert s.timing_steps == (n, 0, 0) and t.steps == n


@pytest.mark.parametrize(("delay", "n"), [c for c in DELAYS if c[1] > 1])
def test_reader_and_certificate_agree_on_delays(delay, n):
    period = n * 1e-3
    k = exact_steps(delay, "1", n)
    keys = {"period": period, "input_delay": float(delay), "measurement_delay": 1.0}
    if k is None:
        with pytest.raises(FTCError, match="only a whole number of steps is exact"):
            scenario(keys)
        with pytest.raises(FTCError, match="cannot be represented exactly"):
            sampled.Timing(period, 1e-3, float(delay), 1.0)
        return
    s = scenario(keys)
    t = sampled.Timing(period, 1e-3, float(delay), 1.0)
    assert s.timing == t.engine == Timing(n, n, k, "rk4")
    assert t.split(t.engine.input_steps) == divmod(k, n)


def test_period_shorter_than_a_step():
    """A period far below dt rounds to 0 steps: whole, but refused by both."""
    with pytest.raises(FTCError, match="not an integer multiple"):
        scenario({"period": 1e-13})
    with pytest.raises(FTCError, match="shorter than dt"):
        sampled.Timing(1e-13, 1e-3)
