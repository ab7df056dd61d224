"""The batched boundary search: a grid, then k points inside every bracket per round.

A *line* is one setting of the fixed quantities (none for a one-quantity envelope; one
value of the first quantity per line for a boundary curve); along it the searched
quantity ``x`` runs over ``[lo, hi]``. Round 0 evaluates ``k + 1`` evenly spaced values
(both ends included) on every line; wherever a criterion's verdict differs between two
neighbours, ``[a, b]`` is a *bracket* of its boundary. Every later round evaluates ``k``
evenly spaced interior points of every bracket still wider than the resolution, all lines
and criteria together, in one call of ``evaluate`` (one engine batch, or one batch per
worker); each bracket is then replaced by the neighbours in ``a, x_1 .. x_k, b`` whose
verdicts differ. A bracket shrinks by ``k + 1`` per round where bisection shrinks by 2, so
``ceil(log(w / r) / log(k + 1))`` rounds reach the resolution ``r`` from a grid spacing
``w`` (bisection: ``log2(w / r)`` rounds of one run each).

Where the verdict does not change on the grid, the criterion holds (or fails) over the whole
range *on the grid*: an excursion narrower than the grid spacing ``(hi - lo) / k`` can be
missed, as by any sampling method. A verdict that changes more than once (not monotone
in ``x``) gives one bracket per change; all are refined.

The search knows nothing of scenarios: ``evaluate`` maps points (tuples: the line's values,
then ``x``) to per-criterion ``(passed, margin)``. Replaying a search with a memoised
``evaluate`` asks for the same points in the same order (they are computed, not drawn), which
is what makes a stored search resumable.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

__all__ = ["Bracket", "LineResult", "Verdict", "search"]

Point = tuple[float, ...]
#: Per criterion: (passed, absolute signed margin).
Verdict = list[tuple[bool, float]]
Evaluate = Callable[[list[Point]], dict[Point, Verdict]]


@dataclass
class Bracket:
    """A boundary of one criterion on one line: the verdict is ``passed_a`` at ``a`` and
    the opposite at ``b`` (``a < b``); ``margin_a``, ``margin_b`` are the margins there."""

    a: float
    b: float
    passed_a: bool
    margin_a: float
    margin_b: float

    @property
    def width(self) -> float:
        return self.b - self.a


@dataclass
class LineResult:
    """One criterion on one line: ``holds`` / ``fails`` on the whole grid, or its brackets."""

    line: tuple[float, ...]
    criterion: int
    status: str  # "holds", "fails" or "boundary"
    brackets: list[Bracket] = field(default_factory=list)


@dataclass
class SearchOutcome:
    """What a search found, and how many rounds and distinct points it asked for."""

    results: list[LineResult]
    rounds: int
    points: int
    complete: bool


def grid_values(lo: float, hi: float, k: int) -> list[float]:
    """``k + 1`` evenly spaced values from ``lo`` to ``hi`` (both included)."""
    n = max(k, 1)
    return [lo + (hi - lo) * i / n for i in range(n)] + [hi]


def interior(a: float, b: float, k: int) -> list[float]:
    """``k`` evenly spaced values strictly inside ``(a, b)``."""
    return [a + (b - a) * i / (k + 1) for i in range(1, k + 1)]


def _brackets(xs: list[float], verdicts: list[tuple[bool, float]]) -> list[Bracket]:
    out = []
    for (x0, (p0, m0)), (x1, (p1, m1)) in zip(
        zip(xs, verdicts, strict=True), zip(xs[1:], verdicts[1:], strict=True), strict=False
    ):
        if p0 != p1:
            out.append(Bracket(x0, x1, p0, m0, m1))
    return out


def search(
    lines: list[tuple[float, ...]],
    lo: float,
    hi: float,
    n_criteria: int,
    resolution: float,
    k: int,
    evaluate: Evaluate,
    max_rounds: int | None = None,
) -> SearchOutcome:
    """Find every criterion's boundaries on every line to ``resolution`` (see the module).

    Parameters
    ----------
    lines
        The fixed quantities' values of each line (``[()]`` for one quantity).
    lo, hi
        The searched quantity's range.
    n_criteria
        How many criteria each verdict holds.
    resolution
        Stop refining a bracket once ``b - a <= resolution``.
    k
        Points per bracket per round (round 0: ``k + 1`` per line).
    evaluate
        The verdicts of a list of points (called once per round).
    max_rounds
        Stop after this many rounds even if brackets are left wider than the resolution
        (``complete`` is then False).
    """
    xs = grid_values(lo, hi, k)
    first = [(*ln, x) for ln in lines for x in xs]
    got = evaluate(first)
    rounds, asked = 1, set(first)
    results: list[LineResult] = []
    for ln in lines:
        for c in range(n_criteria):
            vs = [got[(*ln, x)][c] for x in xs]
            br = _brackets(xs, vs)
            status = "boundary" if br else ("holds" if vs[0][0] else "fails")
            results.append(LineResult(ln, c, status, br))

    def open_brackets() -> list[tuple[LineResult, Bracket]]:
        return [(r, b) for r in results for b in r.brackets if b.width > resolution]

    while open_brackets():
        if max_rounds is not None and rounds >= max_rounds:
            return SearchOutcome(results, rounds, len(asked), complete=False)
        todo = open_brackets()
        pts: dict[Point, None] = {}
        for r, b in todo:
            for x in interior(b.a, b.b, k):
                pts[(*r.line, x)] = None
        got = evaluate(list(pts))
        rounds += 1
        asked.update(pts)
        for r in results:
            new: list[Bracket] = []
            for b in r.brackets:
                if b.width <= resolution:
                    new.append(b)
                    continue
                inner = interior(b.a, b.b, k)
                seq = [b.a, *inner, b.b]
                vs = [
                    (b.passed_a, b.margin_a),
                    *(got[(*r.line, x)][r.criterion] for x in inner),
                    (not b.passed_a, b.margin_b),
                ]
                new.extend(_brackets(seq, vs))
            r.brackets = new
    return SearchOutcome(results, rounds, len(asked), complete=True)
