"""Statistical verdicts of a campaign: exact pass-rate intervals and tail means.

* :func:`clopper_pearson`: the exact (Clopper-Pearson) two-sided interval of a binomial
  proportion, from the beta quantiles (:func:`scipy.special.betaincinv`). Its coverage is at
  least the confidence for every true rate and every number of runs; it is conservative, never
  an approximation. A campaign's ``required_pass_rate`` is judged on its lower bound
  (:func:`meets`).
* :func:`cvar`: the conditional value at risk of a metric, the mean of its worst
  ``worst_fraction`` of the runs (:func:`tail_size` of them, at least one), a run without a
  value (NaN: diverged or failed) being the worst case.
* :func:`format_rate`: ``"93.8 % (88.1-97.3 %)"``, the rate and its interval as printed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from scipy.special import betaincinv

#: Confidence of the pass-rate intervals (two-sided).
CONFIDENCE = 0.95
#: Share of the runs whose mean is the CVaR of a metric.
WORST_FRACTION = 0.1


def clopper_pearson(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float]:
    """Exact two-sided interval of a binomial proportion: ``k`` successes in ``n`` trials.

    With ``a = 1 - confidence``, the bounds are the beta quantiles
    ``lo = B^-1(a / 2; k, n - k + 1)`` and ``hi = B^-1(1 - a / 2; k + 1, n - k)``, with
    ``lo = 0`` for ``k = 0`` and ``hi = 1`` for ``k = n`` (each tail then holds ``a / 2``,
    so ``0 of n`` gives ``hi = 1 - (a / 2) ** (1 / n)`` and ``n of n`` gives
    ``lo = (a / 2) ** (1 / n)``). No trials (``n = 0``) give ``(0, 1)``: nothing is known.

    Parameters
    ----------
    k, n
        Successes and trials, integers with ``0 <= k <= n``.
    confidence
        Two-sided confidence in (0, 1).

    Returns
    -------
    tuple of float
        ``(lo, hi)`` with ``0 <= lo <= k / n <= hi <= 1``.

    Raises
    ------
    ValueError
        When ``k``, ``n`` or ``confidence`` is out of range (a programming error).
    """
    for name, v in (("k", k), ("n", n)):
        if isinstance(v, bool) or not isinstance(v, int | np.integer):
            raise ValueError(f"{name}={v!r} must be an integer")
    if not 0 <= k <= n:
        raise ValueError(f"k={k} successes in n={n} trials: need 0 <= k <= n")
    if not 0.0 < confidence < 1.0:
        raise ValueError(f"confidence={confidence!r} must lie in (0, 1)")
    if n == 0:
        return 0.0, 1.0
    a = 1.0 - confidence
    lo = 0.0 if k == 0 else float(betaincinv(k, n - k + 1, a / 2))
    hi = 1.0 if k == n else float(betaincinv(k + 1, n - k, 1.0 - a / 2))
    return lo, hi


def meets(k: int, n: int, required: float, confidence: float = CONFIDENCE) -> bool:
    """Whether ``k`` passes of ``n`` runs meet a required pass rate: the lower bound of
    their :func:`clopper_pearson` interval is at least ``required``. No runs meet nothing.

    With ``n`` runs the highest lower bound is that of ``n`` of ``n``,
    ``(a / 2) ** (1 / n)`` (:func:`attainable`): a higher requirement (``1.0`` among them)
    can never be met.
    """
    return n > 0 and clopper_pearson(k, n, confidence)[0] >= required


def attainable(n: int, confidence: float = CONFIDENCE) -> float:
    """The highest pass rate ``n`` runs can demonstrate: the lower bound of ``n`` of ``n``
    (0 without runs)."""
    return clopper_pearson(n, n, confidence)[0] if n > 0 else 0.0


def tail_size(n: int, worst_fraction: float = WORST_FRACTION) -> int:
    """How many of ``n`` values form the worst ``worst_fraction``: ``ceil(worst_fraction *
    n)``, at least 1 (0 when ``n = 0``); 13 of 128, 2 of 12, 1 of 5 at 10 %.

    The product is rounded to 9 decimals before the ceiling, so a share that is a whole
    number of values in exact arithmetic (10 % of 130) is not one more through round-off.
    """
    if not 0.0 < worst_fraction <= 1.0:
        raise ValueError(f"worst_fraction={worst_fraction!r} must lie in (0, 1]")
    if n <= 0:
        return 0
    return max(1, min(n, math.ceil(round(worst_fraction * n, 9))))


def cvar(
    values: Sequence[float] | np.ndarray,
    worst_fraction: float = WORST_FRACTION,
    higher_is_worse: bool = True,
) -> float:
    """Conditional value at risk: the mean of the worst :func:`tail_size` values.

    The values are ranked from the worst (the highest when ``higher_is_worse``, else the
    lowest) and the first ``ceil(worst_fraction * n)`` (at least one) are averaged. A NaN
    stands for a run without a value (it diverged or failed) and is the worst case: it ranks
    before every number, so it is in every tail, and the CVaR of values with a NaN is
    infinite (``+inf`` when higher is worse, ``-inf`` otherwise). Infinite values rank as
    numbers.

    Parameters
    ----------
    values
        One value per run; NaN for a run that has none.
    worst_fraction
        The share of the runs in the tail, in (0, 1].
    higher_is_worse
        Direction of the metric: ``True`` for a cost (an error, ``metric <= max``),
        ``False`` for a gain (``metric >= min``).

    Returns
    -------
    float
        The tail mean; NaN for no values.
    """
    v = np.asarray(values, dtype=float).ravel()
    k = tail_size(v.size, worst_fraction)
    if k == 0:
        return math.nan
    if np.isnan(v).any():  # the worst case is in every tail
        return math.inf if higher_is_worse else -math.inf
    ranked = np.sort(v)
    return float(np.mean(ranked[::-1][:k] if higher_is_worse else ranked[:k]))


def format_rate(k: int, n: int, confidence: float = CONFIDENCE) -> str:
    """The pass rate and its :func:`clopper_pearson` interval as printed,
    ``"93.8 % (88.1-97.3 %)"`` for 120 of 128; ``"- (no runs)"`` for none."""
    if n == 0:
        return "- (no runs)"
    lo, hi = clopper_pearson(k, n, confidence)
    return f"{100 * k / n:.1f} % ({100 * lo:.1f}-{100 * hi:.1f} %)"
