"""The MJCF plant's linearisation at rest (ftc.model.linearise) against (123).

The reference is the Jacobian of (123) at rest written out by hand below, not ftc.model.ts;
the T-S vertices are only what the mismatch is measured against.
"""

from __future__ import annotations

import numpy as np
import pytest

from ftc.model.linearise import REST_VERTEX, Linearisation, linearise_at_rest, vertex_mismatch
from ftc.model.params import Params
from ftc.model.plant import load_model
from ftc.model.ts import build_ts_model


def jacobian_123(p: Params) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) of (123) at x = 0, u = 0 (sin(theta_l) ~ theta_l), by hand."""
    A = np.array(
        [
            [0, 1, 0, 0],
            [-p.k / p.Jm, -p.Bv / p.Jm, p.k / p.Jm, 0],
            [0, 0, 0, 1],
            [p.k / p.Jl, 0, -(p.k + p.m * p.g * p.h) / p.Jl, 0],
        ]
    )
    return A, np.array([[0.0], [p.Ktau / p.Jm], [0.0], [0.0]])


@pytest.mark.parametrize(
    "factors", [{}, {"m": 1.2, "k": 0.5, "Bv": 3.0, "h": 2.0}], ids=["table1", "swapped"]
)
def test_linearisation_at_rest_is_the_jacobian_of_123(factors: dict[str, float]) -> None:
    p = Params().scaled(factors)
    lin = linearise_at_rest(load_model(p))
    assert lin.A.shape == (4, 4) and lin.B.shape == (4, 1)
    A, B = jacobian_123(p)
    np.testing.assert_allclose(lin.A, A, rtol=0, atol=1e-9)
    np.testing.assert_allclose(lin.B, B, rtol=0, atol=1e-9)


def test_vertex_mismatch_is_zero_at_the_rest_vertex_only() -> None:
    p = Params()
    ts = build_ts_model(p)
    assert ts.xi(np.zeros(4)) == ts.hi  # the rest vertex is the one with xi at its bound
    err = vertex_mismatch(linearise_at_rest(load_model(p)), ts)
    assert err.shape == (ts.n_vertices,)
    assert err[REST_VERTEX] <= 1e-9
    # The other vertex differs in the (4, 3) entry by (hi - lo) m g h / Jl.
    gap = (ts.hi - ts.lo) * p.mgh / p.Jl
    assert err[1 - REST_VERTEX] == pytest.approx(gap, rel=1e-6)


def test_vertex_mismatch_counts_b_as_well_as_a() -> None:
    ts = build_ts_model(Params())
    lin = Linearisation(A=ts.A[0].copy(), B=ts.B[0] + 0.5)
    assert vertex_mismatch(lin, ts)[0] == 0.5
