"""Small LMI helpers shared by the design, Theorem 1 and the certificate.

Solver hygiene (see ``docs/design.md``, "Solver hygiene"):

* Clarabel is named explicitly (:data:`SOLVER`); cvxpy would otherwise pick SCS for SDPs,
  and SCS has been seen to report "optimal" for points that violate the LMI.
* Every matrix inequality is built from an explicitly symmetric expression
  (:func:`sym`, :func:`bmat_sym`): cvxpy accepts ``>>`` on a non-symmetric expression and
  silently constrains only its symmetric part.
* Strict inequalities ``M < 0`` become ``M <= -eps I`` with ``eps`` scaled to the data
  (:func:`margin`), and the Lyapunov variable's scale is bounded (``I <= P <= kappa I``).
* A solver failure or an infeasible problem becomes :class:`ftc.DesignError` (exit 3)
  naming the LMI and what to relax (:func:`solve`); every solution is re-checked in numpy by
  the caller (:func:`max_eig_sym`, :func:`asymmetry`), and a failed re-check is a
  :class:`ftc.DesignError` too.
"""

from __future__ import annotations

import time
import warnings
from dataclasses import dataclass

import cvxpy as cp
import numpy as np

from ftc import DesignError, InternalError
from ftc.provenance import stamp

#: The conic solver used for every LMI.
SOLVER = cp.CLARABEL

#: Relative strictness margin: ``M < 0`` is imposed as ``M <= -MARGIN_REL * scale * I``.
MARGIN_REL = 1e-6


def sym(expr: cp.Expression) -> cp.Expression:
    """Symmetric part ``(M + M^T) / 2`` of a square cvxpy expression."""
    return (expr + expr.T) / 2


def bmat_sym(upper: list[list[cp.Expression | np.ndarray | None]]) -> cp.Expression:
    """Symmetric block matrix from its upper triangle (``None`` below the diagonal).

    The lower blocks are the explicit transposes of the upper ones, and the diagonal blocks
    are symmetrised, so the result is symmetric by construction (not by cvxpy's reading of
    ``>>``).
    """
    nb = len(upper)
    rows = []
    for r in range(nb):
        row = []
        for c in range(nb):
            if c > r:
                row.append(upper[r][c])
                continue
            blk = upper[c][r]
            if blk is None:
                raise ValueError(f"bmat_sym: block ({c}, {r}) on or above the diagonal is None")
            if c == r:
                row.append(sym(blk) if isinstance(blk, cp.Expression) else (blk + blk.T) / 2)
            else:
                row.append(blk.T)
        rows.append(row)
    return cp.bmat(rows)


def solved(v: cp.Expression) -> np.ndarray:
    """The value of a variable (or expression) of a solved problem.

    Raises
    ------
    InternalError
        When it has no value, i.e. its problem was not solved (:func:`solve` returned, so
        this is a bug).
    """
    val = v.value
    if val is None:
        raise InternalError(
            f"LMI variable of shape {v.shape} has no value: its problem was not solved"
        )
    return val


def margin(*mats: np.ndarray, rel: float = MARGIN_REL) -> float:
    """Strictness margin scaled to the data: ``rel * max(1, max ||M||_2)``."""
    scale = max([1.0] + [float(np.linalg.norm(m, 2)) for m in mats])
    return rel * scale


def max_eig_sym(M: np.ndarray) -> float:
    """Largest eigenvalue of the symmetric part of ``M`` (numpy, no solver involved)."""
    M = np.asarray(M, dtype=float)
    return float(np.linalg.eigvalsh((M + M.T) / 2)[-1])


def min_eig_sym(M: np.ndarray) -> float:
    """Smallest eigenvalue of the symmetric part of ``M``."""
    M = np.asarray(M, dtype=float)
    return float(np.linalg.eigvalsh((M + M.T) / 2)[0])


def asymmetry(M: np.ndarray) -> float:
    """Relative asymmetry ``||M - M^T|| / max(1, ||M||)`` of a solved matrix variable."""
    M = np.asarray(M, dtype=float)
    return float(np.linalg.norm(M - M.T) / max(1.0, float(np.linalg.norm(M))))


@dataclass(frozen=True)
class SolveInfo:
    """What the solver said: status, wall time of the whole solve and of the solver alone."""

    status: str
    wall_time: float
    solver_time: float | None
    iterations: int | None

    def to_json(self) -> dict[str, object]:
        return {
            "status": self.status,
            "wall_time_s": round(self.wall_time, 6),
            "solver_time_s": None if self.solver_time is None else round(self.solver_time, 6),
            "iterations": self.iterations,
        }


def try_solve(problem: cp.Problem) -> SolveInfo:
    """Solve with Clarabel; never raise: a solver error is reported as status ``"error"``."""
    t0 = time.perf_counter()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            problem.solve(solver=SOLVER)
        status = str(problem.status)
    except cp.error.SolverError:
        status = "error"
    wall = time.perf_counter() - t0
    stats = problem.solver_stats if status != "error" else None
    return SolveInfo(
        status=status,
        wall_time=wall,
        solver_time=None if stats is None else stats.solve_time,
        iterations=None if stats is None else stats.num_iters,
    )


def solve(problem: cp.Problem, what: str, relax: str) -> SolveInfo:
    """Solve with Clarabel and turn a failure into a one-line :class:`ftc.DesignError`.

    ``optimal`` and ``optimal_inaccurate`` are returned (the latter happens when the
    optimum sits on a bound of the Lyapunov variable's scale); the caller must re-check the
    solution in numpy either way and treat a failed re-check as a failure.

    Parameters
    ----------
    problem
        The cvxpy problem.
    what
        Name of the LMI, for the message (e.g. ``"tracking LMI (decay 0.55 1/s)"``).
    relax
        What the user can relax when it fails (e.g. ``"lower --decay-tracking"``).
    """
    info = try_solve(problem)
    if info.status in (cp.OPTIMAL, cp.OPTIMAL_INACCURATE):
        return info
    if info.status in (cp.INFEASIBLE, cp.INFEASIBLE_INACCURATE):
        verdict = "is infeasible"
    elif info.status == "error":
        verdict = "could not be solved (Clarabel reported a numerical failure)"
    else:
        verdict = f"was not solved to optimality (status {info.status})"
    raise DesignError(f"{what} {verdict}; {relax}")


def provenance_stamp() -> dict[str, object]:
    """Provenance keys every design shares: the solver, library versions, creation time."""
    prov = stamp()
    return {"solver": "CLARABEL", "versions": prov["versions"], "created": prov["created"]}
