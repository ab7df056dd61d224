"""The T-S model by sector nonlinearity (sections 2.1 and 4.1).

References used here, none of them the code's own output:

* equation (123) written out again below, scalar by scalar, with ``math.sin``;
* the matrices as printed in section 4.1 and the exact values of the project's errata
  (``shared/notes/paper-errata.md``), typed in from the text;
* the sector bounds of sin(x)/x on |x| <= pi/2, known in closed form: 2/pi and 1.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from ftc import FTCError
from ftc.model.params import Params
from ftc.model.ts import (
    PAPER_R,
    Premise,
    build_ts_model,
    nonlinear_vector_field,
    output_matrix,
    printed_ts_model,
)

#: A_1, A_2, B as printed in section 4.1.
PRINTED_A1 = [[0, 1, 0, 0], [-48.6, -1.25, 48.6, 0], [0, 0, 0, 1], [1.95, 0, -2.28, 0]]
PRINTED_A2 = [[0, 1, 0, 0], [-48.6, -1.25, 48.6, 0], [0, 0, 0, 1], [1.95, 0, -2.16, 0]]
PRINTED_B = [[0], [21.6], [0], [0]]
PRINTED_R = [[0.02], [0.01], [0.02], [0]]
PRINTED_C = [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0]]


def eq123(p: Params, x: np.ndarray, u: float) -> np.ndarray:
    """Equation (123), one state at a time, written independently of ftc.model.ts."""
    th_m, w_m, th_l, w_l = (float(v) for v in x)
    return np.array(
        [
            w_m,
            p.k / p.Jm * (th_l - th_m) - p.Bv / p.Jm * w_m + p.Ktau / p.Jm * u,
            w_l,
            -p.k / p.Jl * (th_l - th_m) - p.m * p.g * p.h / p.Jl * math.sin(th_l),
        ]
    )


def sector_states(rng: np.random.Generator, n: int) -> np.ndarray:
    """Random states with |x3| <= pi/2, plus the sector's edges, 0 and tiny x3."""
    x = rng.uniform(-2.0, 2.0, size=(n, 4)) * np.array([1.0, 5.0, 1.0, 5.0])
    x[:, 2] = rng.uniform(-np.pi / 2, np.pi / 2, size=n)
    x[:6, 2] = [np.pi / 2, -np.pi / 2, 0.0, 1e-9, -1e-12, 1e-300]
    return x


# --- the vertices against the paper ------------------------------------------------------


def test_vertices_reproduce_the_printed_matrices_to_their_rounding() -> None:
    ts = build_ts_model()
    # Printed with 3 significant digits; allow half a unit in the second decimal place.
    np.testing.assert_allclose(ts.A[0], PRINTED_A1, rtol=0, atol=0.5e-1)
    np.testing.assert_allclose(ts.A[1], PRINTED_A2, rtol=0, atol=0.5e-1)
    np.testing.assert_allclose(ts.B[0], PRINTED_B, rtol=0, atol=0.5e-1)
    np.testing.assert_allclose(ts.B[1], PRINTED_B, rtol=0, atol=0.5e-1)
    # The structural zeros and ones are exact, and so is R (printed, not derived).
    mask = np.isin(np.asarray(PRINTED_A1, dtype=float), [0.0, 1.0])
    assert np.array_equal(ts.A[0][mask], np.asarray(PRINTED_A1, dtype=float)[mask])
    assert np.array_equal(ts.R[0], PRINTED_R) and np.array_equal(ts.R[1], PRINTED_R)


def sig(x: float, digits: int) -> float:
    return float(f"{x:.{digits - 1}e}")


@pytest.mark.parametrize(
    ("vertex", "row", "col", "exact4", "printed", "printed_is_rounding"),
    [
        (0, 1, 0, -48.65, -48.6, True),  # -k/Jm = -48.6486
        (0, 1, 2, 48.65, 48.6, True),  # k/Jm
        (0, 1, 1, -1.243, -1.25, False),  # -Bv/Jm = -1.2432: 3 digits give -1.24
        (0, 3, 0, 1.935, 1.95, False),  # k/Jl = 1.9355: 3 digits give 1.94
        (0, 3, 2, -2.269, -2.28, False),  # -(k + mgh)/Jl = -2.2690: 3 digits give -2.27
        (1, 3, 2, -2.148, -2.16, False),  # -(k + mgh 2/pi)/Jl = -2.1478: -2.15
    ],
)
def test_which_printed_digits_match(
    vertex: int, row: int, col: int, exact4: float, printed: float, printed_is_rounding: bool
) -> None:
    """The errata's 4-digit values match exactly; only -48.6, 48.6 (and 21.6) are correct
    3-digit roundings, the other four printed entries are one unit off in the last digit."""
    value = float(build_ts_model().A[vertex, row, col])
    assert sig(value, 4) == exact4
    assert (sig(value, 3) == printed) is printed_is_rounding
    assert abs(value - printed) <= 0.5e-1


def test_input_vertex_matches_errata_and_printed_rounding() -> None:
    b = float(build_ts_model().B[0, 1, 0])
    assert sig(b, 4) == 21.62 and sig(b, 3) == 21.6


def test_printed_model_is_exactly_the_printed_numbers() -> None:
    for outputs, C in (("full", np.eye(4)), ("partial", PRINTED_C)):
        pr = printed_ts_model(outputs=outputs)
        assert np.array_equal(pr.A[0], PRINTED_A1)
        assert np.array_equal(pr.A[1], PRINTED_A2)
        assert np.array_equal(pr.B[0], PRINTED_B) and np.array_equal(pr.B[1], PRINTED_B)
        assert np.array_equal(pr.R[0], PRINTED_R) and np.array_equal(pr.R[1], PRINTED_R)
        assert np.array_equal(pr.C, C)


@pytest.mark.parametrize("make", [build_ts_model, printed_ts_model])
def test_affine_split_passes_through_both_vertices(make) -> None:
    ts = make()
    np.testing.assert_allclose(ts.A0 + ts.hi * ts.A_xi, ts.A[0], rtol=0, atol=1e-14)
    np.testing.assert_allclose(ts.A0 + ts.lo * ts.A_xi, ts.A[1], rtol=0, atol=1e-14)


def test_open_loop_eigenvalues_match_the_errata() -> None:
    eig = np.linalg.eigvals(build_ts_model().A[0])
    eig = eig[eig.imag > 0]
    eig = eig[np.argsort(eig.real)]
    np.testing.assert_allclose(eig.real, [-0.60, -0.024], atol=0.005)
    np.testing.assert_allclose(eig.imag, [7.08, 0.57], atol=0.005)


# --- premise, sector and memberships --------------------------------------------------------


def test_premise_bounds_are_two_over_pi_and_one() -> None:
    ts = build_ts_model()
    assert ts.hi == 1.0
    assert ts.lo == pytest.approx(2 / math.pi, abs=1e-15)


def test_xi_at_zero_is_one_and_matches_sin_over_x_elsewhere() -> None:
    ts = build_ts_model()
    assert ts.xi(np.zeros(4)) == 1.0
    x3 = np.array([1e-300, 1e-12, 1e-6, 0.3, -0.7, 1.2, np.pi / 2, -np.pi / 2, 2.5, -3.0])
    x = np.zeros((x3.size, 4))
    x[:, 2] = x3
    ref = np.array([math.sin(v) / v for v in x3])
    np.testing.assert_allclose(ts.xi(x), ref, rtol=1e-15, atol=0)


def test_memberships_of_a_batch() -> None:
    rng = np.random.default_rng(20260101)
    ts = build_ts_model()
    x = rng.normal(size=(500, 4)) * 3.0  # many states outside the sector too
    mu = ts.memberships(x)
    assert mu.shape == (500, 2)
    np.testing.assert_allclose(mu.sum(axis=-1), 1.0, rtol=0, atol=1e-15)
    assert mu.min() >= 0.0 and mu.max() <= 1.0
    # Inside the sector: mu_1 = (xi - 2/pi)/(1 - 2/pi) from the closed-form bounds.
    inside = np.abs(x[:, 2]) <= np.pi / 2
    assert inside.sum() > 100 and (~inside).sum() > 100
    xi = np.array([math.sin(v) / v for v in x[inside, 2]])
    np.testing.assert_allclose(mu[inside, 0], (xi - 2 / np.pi) / (1 - 2 / np.pi), atol=1e-14)
    assert np.array_equal(ts.in_sector(x), inside)


def test_memberships_at_the_sector_edges() -> None:
    ts = build_ts_model()
    x = np.zeros((3, 4))
    x[:, 2] = [0.0, np.pi / 2, -np.pi / 2]
    np.testing.assert_allclose(ts.memberships(x), [[1, 0], [0, 1], [0, 1]], atol=1e-15)


def test_unclipped_memberships_leave_unit_interval_outside_the_sector() -> None:
    ts = build_ts_model()
    x = np.array([[0.0, 0.0, 2.5, 0.0]])
    mu = ts.memberships(x, clip=False)
    assert mu[0, 0] < 0.0 < 1.0 < mu[0, 1]
    np.testing.assert_allclose(mu.sum(), 1.0, atol=1e-15)
    assert not ts.in_sector(x)[0]


def test_batch_shapes() -> None:
    rng = np.random.default_rng(7)
    ts = build_ts_model()
    x = rng.uniform(-1, 1, size=(3, 5, 4))
    u = rng.uniform(-1, 1, size=(3, 5, 1))
    assert ts.xi(x).shape == (3, 5)
    assert ts.memberships(x).shape == (3, 5, 2)
    assert ts.vector_field(x, u).shape == (3, 5, 4)
    assert ts.blend(ts.A, ts.memberships(x)).shape == (3, 5, 4, 4)
    assert nonlinear_vector_field(Params(), x, u).shape == (3, 5, 4)
    assert ts.vector_field(x[0, 0], u[0, 0]).shape == (4,)


# --- exactness of the T-S model inside the sector ------------------------------------------


@pytest.mark.parametrize(
    "params",
    [Params(), Params().scaled({"m": 1.2, "k": 0.5}), Params(Jm=2e-3, Jl=0.2, h=0.1, g=3.7)],
    ids=["table1", "m+20%,k/2", "other"],
)
def test_ts_equals_eq123_inside_the_sector(params: Params) -> None:
    rng = np.random.default_rng(123)
    x = sector_states(rng, 400)
    u = rng.uniform(-5.0, 5.0, size=(400, 1))
    ref = np.array([eq123(params, xi, ui[0]) for xi, ui in zip(x, u, strict=True)])
    ts = build_ts_model(params)
    got = ts.vector_field(x, u)
    err = np.abs(got - ref).max()
    assert err <= 1e-12, err
    # The blended matrices, applied by hand, give the same.
    mu = ts.memberships(x)
    A, B = ts.blend(ts.A, mu), ts.blend(ts.B, mu)
    by_hand = np.einsum("brc,bc->br", A, x) + np.einsum("brc,bc->br", B, u)
    assert np.abs(by_hand - ref).max() <= 1e-12


def test_ts_is_not_exact_outside_the_sector() -> None:
    """With clipped memberships the model is only an approximation for |x3| > pi/2."""
    p = Params()
    x = np.array([0.0, 0.0, 2.5, 0.0])
    got = build_ts_model(p).vector_field(x, np.zeros(1))
    assert abs(got[3] - eq123(p, x, 0.0)[3]) > 1e-3


def test_nonlinear_vector_field_is_eq123_everywhere() -> None:
    rng = np.random.default_rng(99)
    p = Params().scaled({"m": 1.2})
    x = rng.uniform(-6.0, 6.0, size=(300, 4))
    u = rng.uniform(-5.0, 5.0, size=(300, 1))
    ref = np.array([eq123(p, xi, ui[0]) for xi, ui in zip(x, u, strict=True)])
    assert np.abs(nonlinear_vector_field(p, x, u) - ref).max() <= 1e-12


# --- options -------------------------------------------------------------------------------


def test_output_matrices() -> None:
    assert np.array_equal(output_matrix("full"), np.eye(4))
    assert np.array_equal(output_matrix("partial"), PRINTED_C)
    assert np.array_equal(build_ts_model(outputs="partial").C, PRINTED_C)
    with pytest.raises(FTCError, match="outputs"):
        output_matrix("half")


def test_disturbance_matrix_default_and_custom() -> None:
    assert np.array_equal(PAPER_R, PRINTED_R)
    R = np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [0.0, 0.0]])
    ts = build_ts_model(R=R)
    assert ts.R.shape == (2, 4, 2) and np.array_equal(ts.R[1], R)


def test_another_premise_is_an_argument() -> None:
    """xi = cos(x3) on [-1, 1] (a made-up premise): bounds cos(1) and 1."""
    prem = Premise(fn=np.cos, index=2, sector=(-1.0, 1.0), name="cos(x3)")
    ts = build_ts_model(premise=prem)
    assert ts.hi == 1.0 and ts.lo == pytest.approx(math.cos(1.0), abs=1e-15)
    x = np.array([[0.0, 0.0, 0.4, 0.0]])
    mu1 = (math.cos(0.4) - math.cos(1.0)) / (1.0 - math.cos(1.0))
    np.testing.assert_allclose(ts.memberships(x)[0], [mu1, 1 - mu1], atol=1e-15)
    # An asymmetric sector of the default premise: [0.5, 1.5] gives [sinc(1.5), sinc(0.5)].
    ts2 = build_ts_model(premise=Premise(sector=(0.5, 1.5)))
    assert ts2.lo == pytest.approx(math.sin(1.5) / 1.5, abs=1e-15)
    assert ts2.hi == pytest.approx(math.sin(0.5) / 0.5, abs=1e-15)


def test_degenerate_premises_are_refused() -> None:
    with pytest.raises(FTCError, match="constant"):
        build_ts_model(premise=Premise(fn=lambda s: np.ones_like(s)))
    with pytest.raises(FTCError, match="finite interval"):
        build_ts_model(premise=Premise(sector=(1.0, -1.0)))
    with pytest.raises(FTCError, match="finite interval"):
        build_ts_model(premise=Premise(sector=(0.0, float("inf"))))
