"""Model-mismatch statistics between a T-S design model and the MuJoCo plant.

For one run (or a batch of runs) given as a trajectory table (:mod:`ftc.sim.trajectory`)
this module measures how far a two-rule T-S model (:func:`ftc.model.ts.build_ts_model`,
memberships clipped to [0, 1]) is from what the MuJoCo plant actually did:

(i) **shadow simulation**: the T-S model is simulated with classical RK4 at the run's
    ``dt`` from the plant's initial state, under the same applied actuator input
    ``u_act`` (held over each step) and the same disturbance ``d``, realised exactly as
    the plant realises it (:mod:`ftc.model.disturbance`: the velocity rows of ``R d`` as an
    acceleration inside the step, the position rows as a post-step increment). The
    divergence ``e[k] = x_shadow[k] - x[k]`` is summarised per state by its RMS and its
    maximum absolute value over the run.
(ii) **one-step prediction residuals**: from every measured state ``x[k]`` one RK4 step
    of the same model (same input and disturbance split) predicts ``x[k+1]``; the residual
    is ``r[k+1] = prediction - x[k+1]`` (``r[0] = 0``: the initial state is given). These
    are computed for all k at once (vectorised).
(iii) **time out of sector**: ``dt`` times the number of rows whose ``in_sector`` is 0
    (the T-S model is exact only for ``|theta_l| <= pi/2``).
(iv) when the controller was designed on different (nominal) parameters than the plant
    has, (i) and (ii) again against the T-S model of the *design* parameters.

With the plant's own parameters and the state inside the sector, (i) and (ii) are at the
integrator's round-off (about 1e-13), because MuJoCo's RK4 integrates the same vector
field with the same held input; outside the sector they measure the clipping of the
memberships, and with swapped parameters (iv) measures the parameter error.

The shadow simulation is sequential in time. For the flexible joint's sparsity (124), the
model of every run here, it is compiled code (:func:`_shadow_flexible_joint`, numba through
:mod:`ftc.sim.compiled`: compiled on first use, cached on disk), one loop over the runs
and the steps, for one run or a batch alike. Any other two-rule model runs on general term
lists: a loop over Python floats per run (:meth:`Kernels.shadow_scalar`), or, for a batch
of at least :data:`BATCH_THRESHOLD` runs, one loop over time of numpy operations on arrays
of shape ``(B,)`` (:meth:`Kernels.shadow_batch`). The one-step predictions are one
vectorised numpy step (:meth:`Kernels.step_array`). All evaluate the same terms in the
same order, so a state gets the same bits on every path except for the premise: the float
loops and the compiled kernel compute sin(x3)/x3 as ``sin(z) / z``, the numpy paths as
:func:`ftc.model.ts.sinc`, which may differ in the last bit. ``bench/bench_mismatch.py``
measures their cost (``docs/speed.md``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, cast

import mujoco
import numpy as np

from ftc import FTCError
from ftc.errors import InternalError
from ftc.model.disturbance import POSITION_ROWS, VELOCITY_ROWS, disturbance_qfrc, position_increment
from ftc.model.params import Params
from ftc.model.plant import (
    X_FROM_FULLPHYSICS,
    BatchPlant,
    PlantSettings,
    fullphysics_from_x,
    load_model,
)
from ftc.model.ts import TSModel, build_ts_model, sinc
from ftc.sim.compiled import kernel
from ftc.sim.trajectory import STATE

#: Batches at least this large of a model other than the flexible joint's use the numpy
#: (batch-axis) shadow simulation; the flexible joint's always runs compiled.
BATCH_THRESHOLD = 32

#: Keys of the series returned by :func:`mismatch_stats` for the plant-parameter model;
#: the design-model series carry the prefix ``"design/"``.
SERIES_KINDS = ("shadow", "residual")


# --------------------------------------------------------------------------------------
# RK4 of the blended T-S model
# --------------------------------------------------------------------------------------

#: A state component, input or coefficient: a float in the scalar loops, an array in the
#: batch and vectorised ones (the same code serves both).
Value = Any


def _sinc_float(z: float) -> float:
    """The premise sin(z)/z of a float (1 at z = 0), in plain Python arithmetic.

    The scalar shadow simulation's form of :func:`ftc.model.ts.sinc`, which goes through
    numpy (``np.sinc(z / pi)``) and so can differ from this one in the last bit.
    """
    return math.sin(z) / z if z != 0.0 else 1.0


@dataclass(frozen=True, slots=True)
class _Term:
    """One nonzero term ``c * v`` of a row of the blended right-hand side.

    ``v`` is entry ``var`` of ``[z_0 .. z_{n-1}, u_0 .. u_{p-1}]`` and its coefficient is
    ``c = a + mu da``, the vertex-2 entry ``a`` plus ``mu = mu_1`` times the vertex
    difference ``da`` (vertex 1 minus vertex 2), written in the fewest operations:
    ``v`` (``a = 1``, ``da = 0``), ``a*v`` (``da = 0``), ``(mu*da)*v`` (``a = 0``) or
    ``(a + mu*da)*v``. Skipping zero terms and multiplications by one keeps the rows
    cheap for the sparse matrices of (124). Multiplying by 1.0 changes no bit; a
    ``0.0*v`` term, on the other hand, would differ from its absence for a non-finite
    ``v`` or a signed zero, and the definition here is that it is absent.
    """

    var: int
    a: float
    da: float

    @property
    def form(self) -> str:
        """``"one"``, ``"const"``, ``"mu"`` or ``"blend"``: which of the four forms."""
        if self.da == 0.0:
            return "one" if self.a == 1.0 else "const"
        return "mu" if self.a == 0.0 else "blend"

    def value(self, mu: Value, v: Value) -> Value:
        """The term's value for weight ``mu`` and variable value ``v``."""
        if self.da == 0.0:
            return v if self.a == 1.0 else self.a * v
        if self.a == 0.0:
            return (mu * self.da) * v
        return (self.a + mu * self.da) * v


@dataclass(frozen=True)
class _Row:
    """A row of the right-hand side: its terms in order (states, then inputs) and the
    position in ``g`` of the disturbance acceleration added last (None: not a velocity
    row)."""

    terms: tuple[_Term, ...]
    accel: int | None


def _rows(model: TSModel) -> tuple[_Row, ...]:
    """The rows of ``(A_2 + mu dA) z + (B_2 + mu dB) u + g`` with their nonzero terms."""
    A2, dA = model.A[1], model.A[0] - model.A[1]
    B2, dB = model.B[1], model.B[0] - model.B[1]
    n, p = B2.shape
    vel = [i for i in VELOCITY_ROWS if i < n]
    rows = []
    for i in range(n):
        entries = [(float(A2[i, j]), float(dA[i, j])) for j in range(n)]
        entries += [(float(B2[i, j]), float(dB[i, j])) for j in range(p)]
        terms = tuple(
            _Term(var, a, da) for var, (a, da) in enumerate(entries) if a != 0.0 or da != 0.0
        )
        rows.append(_Row(terms, vel.index(i) if i in vel else None))
    return tuple(rows)


@dataclass(frozen=True)
class _FlexibleJoint:
    """The coefficients of a T-S model with the sparsity of the flexible joint (124)::

        theta_m' = omega_m
        omega_m' = a10 theta_m + a11 omega_m + a12 theta_l + b1 u + g1
        theta_l' = omega_l
        omega_l' = a30 theta_m + (a32 + mu d32) theta_l + g3

    with the premise sin(theta_l)/theta_l. For such a model :class:`Kernels` uses these
    rows written out (:meth:`rhs`, and inline in the compiled shadow simulation
    :func:`_shadow_flexible_joint`) instead of its term lists: the same terms in the same
    order, with ``a*v`` also where a coefficient happens to be 1 (``1.0*v == v``).
    """

    a10: float
    a11: float
    a12: float
    b1: float
    a30: float
    a32: float
    d32: float

    @classmethod
    def match(cls, model: TSModel, rows: tuple[_Row, ...]) -> _FlexibleJoint | None:
        """The coefficients when ``model`` has exactly that structure, else None."""
        if (
            model.B.shape[1:] != (4, 1)
            or tuple(POSITION_ROWS) != (0, 2)
            or model.premise.fn is not sinc
            or model.premise.index != 2
        ):
            return None
        const = {"one", "const"}
        pattern = (  # per row: (variable, allowed forms) of each term, and the accel slot
            (((1, {"one"}),), None),
            (((0, const), (1, const), (2, const), (4, const)), 0),
            (((3, {"one"}),), None),
            (((0, const), (2, {"blend"})), 1),
        )
        for row, (want, accel) in zip(rows, pattern, strict=True):
            if row.accel != accel or len(row.terms) != len(want):
                return None
            if any(
                t.var != v or t.form not in forms
                for t, (v, forms) in zip(row.terms, want, strict=True)
            ):
                return None
        r1, r3 = rows[1].terms, rows[3].terms
        return cls(r1[0].a, r1[1].a, r1[2].a, r1[3].a, r3[0].a, r3[1].a, r3[1].da)

    def rhs(
        self, z: Sequence[Value], u: Sequence[Value], g: Sequence[Value], mu: Value
    ) -> list[Value]:
        """The four rows above (the terms of :meth:`Kernels.rhs`, written out)."""
        z0, z1, z2, z3 = z
        return [
            z1,
            self.a10 * z0 + self.a11 * z1 + self.a12 * z2 + self.b1 * u[0] + g[0],
            z3,
            self.a30 * z0 + (self.a32 + mu * self.d32) * z2 + g[1],
        ]


@kernel
def _shadow_flexible_joint(
    c: np.ndarray, lo: float, hi: float, x0: np.ndarray, cols: np.ndarray, dt: float,
    out: np.ndarray,
) -> None:  # fmt: skip
    """The shadow simulation of a batch of runs of a flexible-joint model, compiled.

    The four RK4 stages of :meth:`_FlexibleJoint.rhs` per run and step, with the premise
    ``sin(z) / z`` (:func:`_sinc_float`) and the clipped weight of
    :meth:`ftc.model.ts.TSModel.blend_weight` (``(xi - lo) * (1 / (hi - lo))``) inline:
    the arithmetic of :meth:`Kernels.shadow_scalar` on the same model, term for term and
    in the same order (``k1 + 2 k2 + 2 k3 + k4`` summed left to right), so the same bits
    (compiled by :func:`ftc.sim.compiled.kernel`: no fastmath, no fused multiply-add).

    Parameters
    ----------
    c
        ``(a10, a11, a12, b1, a30, a32, d32)`` of :class:`_FlexibleJoint`.
    lo, hi
        The premise's sector bounds of the T-S model.
    x0
        Initial states ``(B, 4)``.
    cols
        Per run and step ``(B, T - 1, 5)``: input, the two velocity-row accelerations,
        the two position-row increments.
    dt
        Step length [s].
    out
        ``(B, T, 4)``, filled with NaN by the caller: rows 0 .. k of run b are written,
        up to the last finite state (a non-finite next state ends the run).
    """
    a10, a11, a12, b1, a30, a32, d32 = c[0], c[1], c[2], c[3], c[4], c[5], c[6]
    inv = 1.0 / (hi - lo)
    h2 = 0.5 * dt
    h6 = dt / 6.0
    for b in range(x0.shape[0]):
        y0, y1, y2, y3 = x0[b, 0], x0[b, 1], x0[b, 2], x0[b, 3]
        first = out[b, 0]
        first[0], first[1], first[2], first[3] = y0, y1, y2, y3
        for k in range(cols.shape[1]):
            u, g1, g3 = cols[b, k, 0], cols[b, k, 1], cols[b, k, 2]
            z0, z1, z2, z3 = y0, y1, y2, y3
            s0 = s1 = s2 = s3 = 0.0
            for stage in range(4):  # k1 .. k4, summed as k1 + 2 k2 + 2 k3 + k4
                xi = math.sin(z2) / z2 if z2 != 0.0 else 1.0
                mu = ((hi if xi > hi else (lo if xi < lo else xi)) - lo) * inv
                r0 = z1
                r1 = a10 * z0 + a11 * z1 + a12 * z2 + b1 * u + g1
                r2 = z3
                r3 = a30 * z0 + (a32 + mu * d32) * z2 + g3
                if stage == 0:
                    s0, s1, s2, s3 = r0, r1, r2, r3
                elif stage == 3:
                    s0, s1, s2, s3 = s0 + r0, s1 + r1, s2 + r2, s3 + r3
                else:
                    s0, s1, s2, s3 = s0 + 2.0 * r0, s1 + 2.0 * r1, s2 + 2.0 * r2, s3 + 2.0 * r3
                h = dt if stage == 2 else h2
                z0, z1, z2, z3 = y0 + h * r0, y1 + h * r1, y2 + h * r2, y3 + h * r3
            n0 = y0 + h6 * s0 + cols[b, k, 3]
            n1 = y1 + h6 * s1
            n2 = y2 + h6 * s2 + cols[b, k, 4]
            n3 = y3 + h6 * s3
            total = n0 + n1 + n2 + n3
            if total - total != 0.0:  # inf or NaN
                break
            y0, y1, y2, y3 = n0, n1, n2, n3
            row = out[b, k + 1]
            row[0], row[1], row[2], row[3] = y0, y1, y2, y3


class Kernels:
    """Classical RK4 steps of one two-rule T-S model, for floats and for numpy arrays.

    The T-S model (6) is simulated in its affine form (the memberships sum to one),

        x' = (A_2 + mu dA) x + (B_2 + mu dB) u + g,   dA = A_1 - A_2,  dB = B_1 - B_2,

    with ``mu = mu_1`` from :meth:`ftc.model.ts.TSModel.blend_weight` of the premise (clipped,
    so a convex blend also out of the sector) and ``g`` the velocity-row acceleration of
    ``R d`` (:mod:`ftc.model.disturbance`); the position-row increment ``q`` is added after the
    step. Each row sums its nonzero terms (:class:`_Term`) from left to right: states
    ``j = 0 .. n-1``, then inputs, then ``g``. The premise is :func:`_sinc_float` for
    floats when the model's is the default sin(x3)/x3, else the model's own function.

    Parameters
    ----------
    model
        A T-S model with two vertices.
    specialise
        Use the written-out rows of :class:`_FlexibleJoint` (and the compiled shadow
        simulation :meth:`shadow_compiled`) when the model has that structure; False
        keeps the general term lists (same bits, slower; for tests and benchmarks).

    Raises
    ------
    FTCError
        When the model does not have two vertices.
    """

    def __init__(self, model: TSModel, specialise: bool = True) -> None:
        if model.n_vertices != 2:
            raise FTCError(f"mismatch statistics need a two-rule T-S model, got {model.n_vertices}")
        self.model = model
        self.n, self.p = model.B.shape[1:]
        self.n_vel = sum(1 for i in VELOCITY_ROWS if i < self.n)
        self.pos = [i for i in POSITION_ROWS if i < self.n]
        self.rows = _rows(model)
        self.flexible_joint = _FlexibleJoint.match(model, self.rows) if specialise else None
        fn, idx = model.premise.fn, model.premise.index
        self._premise_float: Callable[[float], float] = (
            _sinc_float if fn is sinc else (lambda z: float(fn(np.asarray(z))))
        )
        self._index = idx

    def rhs(
        self, z: Sequence[Value], u: Sequence[Value], g: Sequence[Value], mu: Value
    ) -> list[Value]:
        """Right-hand side of every row for states ``z``, inputs ``u``, accelerations ``g``.

        Rows without a term are the constant 0.0 (a float, also in array mode).
        """
        if self.flexible_joint is not None:
            return self.flexible_joint.rhs(z, u, g, mu)
        zu = [*z, *u]
        out = []
        for row in self.rows:
            total = None
            for t in row.terms:
                v = t.value(mu, zu[t.var])
                total = v if total is None else total + v
            if row.accel is not None:
                a = g[row.accel]
                total = a if total is None else total + a
            out.append(0.0 if total is None else total)
        return out

    def weight(self, z: Sequence[Value], floats: bool) -> Value:
        """The weight mu = mu_1 at the states ``z`` (floats, or arrays)."""
        zi = z[self._index]
        xi = self._premise_float(zi) if floats else self.model.premise.fn(zi)
        return self.model.blend_weight(xi)

    def step(
        self,
        y: Sequence[Value],
        u: Sequence[Value],
        g: Sequence[Value],
        q: Sequence[Value],
        dt: float,
        floats: bool,
    ) -> list[Value]:
        """One RK4 step of the state components ``y`` (held ``u`` and ``g``, then ``+ q``)."""
        h2 = 0.5 * dt
        h6 = dt / 6.0
        k1 = self.rhs(y, u, g, self.weight(y, floats))
        z = [yi + h2 * ki for yi, ki in zip(y, k1, strict=True)]
        k2 = self.rhs(z, u, g, self.weight(z, floats))
        z = [yi + h2 * ki for yi, ki in zip(y, k2, strict=True)]
        k3 = self.rhs(z, u, g, self.weight(z, floats))
        z = [yi + dt * ki for yi, ki in zip(y, k3, strict=True)]
        k4 = self.rhs(z, u, g, self.weight(z, floats))
        nxt = [
            yi + h6 * (a + 2.0 * b + 2.0 * c + d)
            for yi, a, b, c, d in zip(y, k1, k2, k3, k4, strict=True)
        ]
        for qi, i in zip(q, self.pos, strict=True):
            nxt[i] = nxt[i] + qi
        return nxt

    def shadow_scalar(
        self, x0: tuple[float, ...], cols: list[list[float]], dt: float
    ) -> tuple[list[tuple[float, ...]], int]:
        """Simulate one run on Python floats.

        Parameters
        ----------
        x0
            Initial state, n floats.
        cols
            The per-step inputs as columns (each a list over the steps): the p inputs,
            then the velocity-row accelerations, then the position-row increments.
        dt
            Step length [s].

        Returns
        -------
        rows : list of tuple
            The visited states, the initial state first.
        k_stop : int
            Steps taken: the column length, or fewer when the next state was non-finite
            (that state is not in ``rows``).
        """
        p, nv = self.p, self.n_vel
        y: list[float] = list(x0)
        rows = [tuple(x0)]
        for vals in zip(*cols, strict=True):
            nxt = self.step(y, vals[:p], vals[p : p + nv], vals[p + nv :], dt, floats=True)
            s = nxt[0]
            for v in nxt[1:]:
                s = s + v
            if s - s != 0.0:  # inf or NaN
                break
            y = nxt
            rows.append(tuple(y))
        return rows, len(rows) - 1

    def shadow_compiled(self, x0: np.ndarray, cols: np.ndarray, dt: float) -> np.ndarray:
        """Simulate a batch of runs of a flexible-joint model in compiled code.

        ``x0`` is ``(B, 4)``, ``cols`` ``(B, T - 1, 5)`` (the columns of
        :meth:`shadow_scalar` on a last axis); returns the states ``(B, T, 4)``, NaN from
        the first non-finite state of a run on. The bits of :meth:`shadow_scalar`
        (:func:`_shadow_flexible_joint`).

        Raises
        ------
        InternalError
            When the model has not the flexible joint's structure.
        """
        c = self.flexible_joint
        if c is None:
            raise InternalError("shadow_compiled needs a flexible-joint model")
        coef = np.array([c.a10, c.a11, c.a12, c.b1, c.a30, c.a32, c.d32])
        nb, steps = cols.shape[:2]
        out = np.full((nb, steps + 1, 4), np.nan)
        x0 = np.ascontiguousarray(x0, dtype=float)
        cols = np.ascontiguousarray(cols, dtype=float)
        _shadow_flexible_joint(coef, float(self.model.lo), float(self.model.hi), x0, cols, dt, out)
        return out

    def shadow_batch(
        self, x0: list[np.ndarray], cols: list[np.ndarray], dt: float, outs: list[np.ndarray]
    ) -> None:
        """Simulate a batch, one numpy step over the batch axis per time step.

        ``x0`` holds n arrays ``(B,)``, ``cols`` arrays ``(T - 1, B)`` in the order of
        :meth:`shadow_scalar`, and ``outs`` n arrays ``(T, B)`` whose rows 1.. are written
        (row 0 is left to the caller).
        """
        p, nv = self.p, self.n_vel
        y: list[np.ndarray] = list(x0)
        for k, vals in enumerate(zip(*cols, strict=True), start=1):
            y = self.step(y, vals[:p], vals[p : p + nv], vals[p + nv :], dt, floats=False)
            for out, yi in zip(outs, y, strict=True):
                out[k] = yi

    def step_array(
        self, x: np.ndarray, u: np.ndarray, g: np.ndarray, q: np.ndarray, dt: float
    ) -> np.ndarray:
        """One RK4 step for states ``(..., n)``, inputs ``(..., p)``, accelerations
        ``(..., n_vel)`` and increments ``(..., n_pos)``, vectorised over the leading axes.
        """
        nxt = self.step(
            [x[..., i] for i in range(self.n)],
            [u[..., j] for j in range(self.p)],
            [g[..., c] for c in range(self.n_vel)],
            [q[..., c] for c in range(len(self.pos))],
            dt,
            floats=False,
        )
        return np.stack(np.broadcast_arrays(*nxt), axis=-1)


@lru_cache(maxsize=64)
def _kernels_for(params: Params) -> Kernels:
    return Kernels(build_ts_model(params))


def kernels(model: TSModel | Params) -> Kernels:
    """RK4 kernels of a T-S model (cached when given by its parameters)."""
    if isinstance(model, Params):
        return _kernels_for(model)
    return Kernels(model)


# --------------------------------------------------------------------------------------
# Input handling
# --------------------------------------------------------------------------------------


def _disturbance_terms(
    R: np.ndarray, d: np.ndarray, dt: float, lead: tuple[int, ...]
) -> tuple[np.ndarray, np.ndarray]:
    """Velocity-row accelerations (..., n_vel) and position-row increments (..., n_pos)."""
    R = np.asarray(R, dtype=float)
    if R.ndim == 1:
        R = R[:, None]
    if R.ndim != 2 or R.shape[0] != len(STATE):
        raise FTCError(f"R must be a {len(STATE)} x q matrix, got shape {R.shape}")
    q = R.shape[1]
    d = np.asarray(d, dtype=float)
    if d.shape == lead and q == 1:
        d = d[..., None]
    if d.shape != (*lead, q):
        raise FTCError(
            f"disturbance d has shape {d.shape}; expected {lead} (q = 1) or {(*lead, q)}"
        )
    g = d @ R[list(VELOCITY_ROWS)].T
    inc = dt * (d @ R[list(POSITION_ROWS)].T)
    return g, inc


def _states(traj: Mapping[str, np.ndarray]) -> np.ndarray:
    missing = [s for s in (*STATE, "u_act") if s not in traj]
    if missing:
        raise FTCError(f"trajectory lacks column(s) {', '.join(missing)}")
    cols = [np.asarray(traj[s], dtype=float) for s in STATE]
    shape = cols[0].shape
    if any(c.shape != shape for c in cols) or len(shape) not in (1, 2) or shape[-1] < 1:
        raise FTCError(f"state columns must all have shape (T,) or (B, T), got {shape}")
    return np.stack(cols, axis=-1)


def shadow_simulation(
    model: TSModel | Params,
    x0: np.ndarray,
    u: np.ndarray,
    g: np.ndarray,
    inc: np.ndarray,
    dt: float,
) -> np.ndarray:
    """Simulate a T-S model with RK4 under held inputs and a split disturbance.

    Parameters
    ----------
    model
        The T-S model, or physical parameters to build it from.
    x0
        Initial states, shape ``(n,)`` or ``(B, n)``.
    u
        Inputs held over each step, shape ``(T, p)`` or ``(B, T, p)``.
    g
        Accelerations added to the velocity rows, ``(T, 2)`` or ``(B, T, 2)``.
    inc
        Increments added to the position rows after each step, ``(T, 2)`` or ``(B, T, 2)``.
    dt
        Step length [s].

    Returns
    -------
    numpy.ndarray
        States ``(T, n)`` or ``(B, T, n)``: row k is the state at ``k dt`` (row 0 is
        ``x0``; the inputs of the last row are not used). Once a state becomes non-finite
        the rest of the run is NaN.
    """
    ker = kernels(model)
    x0 = np.asarray(x0, dtype=float)
    single = x0.ndim == 1
    if single:
        x0, u, g, inc = x0[None], u[None], g[None], inc[None]
    nb, T = u.shape[:2]
    if ker.flexible_joint is not None:
        out = ker.shadow_compiled(x0, np.concatenate([u, g, inc], axis=-1)[:, : T - 1], float(dt))
        return out[0] if single else out
    out = np.full((nb, T, x0.shape[-1]), np.nan)
    if nb < BATCH_THRESHOLD:
        for b in range(nb):
            cols = np.concatenate([u[b], g[b], inc[b]], axis=-1)[: T - 1].T.tolist()
            rows, _ = ker.shadow_scalar(tuple(x0[b].tolist()), cols, float(dt))
            out[b, : len(rows)] = rows
    else:
        cols = list(np.concatenate([u, g, inc], axis=-1)[:, : T - 1].transpose(2, 1, 0))
        outs = list(np.empty((x0.shape[-1], T, nb)))
        with np.errstate(all="ignore"):
            ker.shadow_batch(list(x0.T), cols, float(dt), outs)
        out = np.stack(outs, axis=-1).transpose(1, 0, 2)
        out[:, 0] = x0
        # numpy's stubs type all(axis=-1) as "scalar or array"; on (B, T, n) it is (B, T)
        bad = cast(np.ndarray, ~np.isfinite(out).all(axis=-1))
        first = np.where(bad.any(axis=1), bad.argmax(axis=1), T)
        out[np.arange(T)[None, :] >= first[:, None]] = np.nan
    return out[0] if single else out


def one_step_predictions(
    model: TSModel | Params, x: np.ndarray, u: np.ndarray, g: np.ndarray, inc: np.ndarray, dt: float
) -> np.ndarray:
    """One RK4 step of the model from every state: prediction of ``x[..., k+1, :]``.

    Shapes as in :func:`shadow_simulation`, with ``x`` of shape ``(..., T, n)``; the result
    has the same shape as ``x`` and row k holds the prediction made from row k.
    """
    with np.errstate(all="ignore"):
        return kernels(model).step_array(x, u, g, inc, dt)


# --------------------------------------------------------------------------------------
# Statistics
# --------------------------------------------------------------------------------------


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _per_state(values: np.ndarray, mask: np.ndarray | None = None) -> dict[str, dict[str, Any]]:
    """RMS and max |.| per state of a ``(T, n)`` series over finite (and masked) rows."""
    ok = np.isfinite(values).all(axis=-1)
    if mask is not None:
        ok &= mask
    v = values[ok]
    out: dict[str, Any] = {"rms": {}, "max": {}}
    for i, s in enumerate(STATE):
        if v.shape[0] == 0:
            out["rms"][s] = out["max"][s] = None
        else:
            out["rms"][s] = _finite_or_none(np.sqrt(np.mean(v[:, i] ** 2)))
            out["max"][s] = _finite_or_none(np.max(np.abs(v[:, i])))
    out["rows"] = int(ok.sum())
    return out


def _model_stats(
    params: Params | TSModel,
    x: np.ndarray,
    u: np.ndarray,
    g: np.ndarray,
    inc: np.ndarray,
    dt: float,
    in_sector: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, list[dict[str, Any]]]:
    """Shadow divergence and one-step residuals (B, T, n) and their per-run summaries."""
    shadow = shadow_simulation(params, x[:, 0], u, g, inc, dt)
    div = shadow - x
    pred = one_step_predictions(params, x[:, :-1], u[:, :-1], g[:, :-1], inc[:, :-1], dt)
    res = np.zeros_like(x)
    res[:, 1:] = pred - x[:, 1:]
    both_in = np.zeros_like(in_sector)
    both_in[:, 1:] = in_sector[:, 1:] & in_sector[:, :-1]
    summaries = []
    for b in range(x.shape[0]):
        nonfinite = ~np.isfinite(shadow[b]).all(axis=-1)
        summaries.append(
            {
                "params": params.to_dict() if isinstance(params, Params) else None,
                "shadow": {
                    **_per_state(div[b]),
                    "final_norm": _finite_or_none(float(np.linalg.norm(div[b, -1]))),
                    "diverged_at": (float(nonfinite.argmax() * dt) if nonfinite.any() else None),
                },
                "residual": _per_state(res[b, 1:]),
                "residual_in_sector": _per_state(res[b, 1:], both_in[b, 1:]),
            }
        )
    return div, res, summaries


def sector_summary(in_sector: np.ndarray, dt: float) -> dict[str, Any]:
    """Time out of the sector, its fraction, the first exit time and the number of exits.

    ``in_sector`` is 1/0 (or bool) per row; NaN rows (a run stopped after divergence)
    count neither in nor out.
    """
    ins = np.asarray(in_sector, dtype=float)
    valid = np.isfinite(ins)
    out = valid & (ins == 0)
    inside = valid & (ins != 0)
    exits = np.flatnonzero(inside[:-1] & out[1:]) + 1
    if out.size and out[0]:
        exits = np.concatenate([[0], exits])
    n_valid = int(valid.sum())
    return {
        "time_out_s": float(out.sum() * dt),
        "fraction_out": float(out.sum() / n_valid) if n_valid else 0.0,
        "first_exit_t": float(exits[0] * dt) if exits.size else None,
        "n_exits": int(exits.size),
    }


def mismatch_stats(
    traj: Mapping[str, np.ndarray],
    params: Params,
    dt: float,
    R: np.ndarray,
    design_params: Params | TSModel | None = None,
) -> tuple[dict[str, np.ndarray], dict[str, Any] | list[dict[str, Any]]]:
    """Model-mismatch series and summary statistics of one run or a batch of runs.

    Parameters
    ----------
    traj
        Trajectory table (:data:`ftc.sim.trajectory.COLUMNS`); uses the state columns,
        ``u_act``, ``d`` (zero when absent) and ``in_sector`` (computed from ``theta_l``
        when absent). Columns of shape ``(T,)`` for one run or ``(B, T)`` for a batch;
        ``d`` may carry a trailing axis of length q when ``R`` has q > 1 columns.
    params
        Physical parameters of the plant that produced the trajectory.
    dt
        Control step [s]; row k is at ``t = k dt``.
    R
        Disturbance distribution matrix (4 x q) of the run.
    design_params
        Parameters the controller was designed on, or the design T-S model itself (e.g.
        :func:`ftc.model.ts.printed_ts_model` for the paper's gains). When given and different
        from ``params``, the statistics are repeated against that model.

    Returns
    -------
    series : dict[str, numpy.ndarray]
        Arrays shaped like the trajectory columns, keyed ``"shadow/<state>"`` (shadow
        divergence ``x_shadow - x``), ``"residual/<state>"`` (one-step residual, row 0 is
        0) and, with distinct design parameters, ``"design/shadow/<state>"`` and
        ``"design/residual/<state>"``. States are rad and rad/s.
    summary : dict or list of dict
        Per run (a list for a batch), JSON-ready (non-finite numbers are None)::

            {"dt", "n_steps",
             "model":  {"params", "shadow": {"rms": {state: ..}, "max": {..}, "rows",
                        "final_norm", "diverged_at"}, "residual": {..},
                        "residual_in_sector": {..}},
             "design": same as "model", or None,
             "sector": {"time_out_s", "fraction_out", "first_exit_t", "n_exits"}}
    """
    if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
        raise FTCError(f"dt={dt!r} must be a positive number")
    x = _states(traj)
    single = x.ndim == 2
    if single:
        x = x[None]
    lead = x.shape[:2]
    if lead[1] < 2:
        raise FTCError("a trajectory needs at least two rows for mismatch statistics")
    u = np.asarray(traj["u_act"], dtype=float).reshape(lead)[..., None]
    d = traj.get("d")
    d = np.zeros(lead) if d is None else np.asarray(d, dtype=float)
    if single:
        d = d[None]
    g, inc = _disturbance_terms(R, d, float(dt), lead)
    if "in_sector" in traj:
        sector_col = np.asarray(traj["in_sector"], dtype=float).reshape(lead)
    else:
        sector_col = np.where(np.isfinite(x[..., 2]), build_ts_model(params).in_sector(x), np.nan)
    in_sector = np.nan_to_num(sector_col, nan=0.0) != 0

    series: dict[str, np.ndarray] = {}
    div, res, msum = _model_stats(params, x, u, g, inc, float(dt), in_sector)
    for i, s in enumerate(STATE):
        series[f"shadow/{s}"] = div[..., i]
        series[f"residual/{s}"] = res[..., i]
    dsum: list[dict[str, Any] | None] = [None] * lead[0]
    if design_params is not None and (
        isinstance(design_params, TSModel) or design_params != params
    ):
        ddiv, dres, dsum_ = _model_stats(design_params, x, u, g, inc, float(dt), in_sector)
        dsum = list(dsum_)
        for i, s in enumerate(STATE):
            series[f"design/shadow/{s}"] = ddiv[..., i]
            series[f"design/residual/{s}"] = dres[..., i]
    summaries = [
        {
            "dt": float(dt),
            "n_steps": int(lead[1]),
            "model": msum[b],
            "design": dsum[b],
            "sector": sector_summary(sector_col[b], float(dt)),
        }
        for b in range(lead[0])
    ]
    if single:
        return {k: v[0] for k, v in series.items()}, summaries[0]
    return series, summaries


# --------------------------------------------------------------------------------------
# Open-loop plant trajectories (tests, benchmarks, studies without the engine)
# --------------------------------------------------------------------------------------


def plant_trajectory(
    u_act: np.ndarray,
    d: np.ndarray | None = None,
    *,
    params: Params | None = None,
    R: np.ndarray | None = None,
    x0: np.ndarray | None = None,
    dt: float = 1e-3,
    model: mujoco.MjModel | None = None,
) -> dict[str, np.ndarray]:
    """Step the MuJoCo plant open loop and return a full trajectory table.

    The plant is driven exactly as the simulation engine drives it, one
    :meth:`ftc.model.plant.BatchPlant.step` per step: ``ctrl = u_act[k]`` and ``qfrc_applied``
    from :func:`ftc.model.disturbance.disturbance_qfrc` held over step k, then
    :func:`ftc.model.disturbance.position_increment` added to the positions.

    Parameters
    ----------
    u_act
        Actuator input per step [V], shape ``(T,)``.
    d
        Disturbance per step, ``(T,)`` or ``(T, q)``; zero when omitted.
    params
        Plant parameters (Table 1 by default).
    R
        Disturbance distribution (4 x q); the paper's by default.
    x0
        Initial state; zero by default.
    dt
        Time step [s], also the MuJoCo timestep.
    model
        A compiled model to use instead of compiling one from ``params``.

    Returns
    -------
    dict[str, numpy.ndarray]
        Every column of :data:`ftc.sim.trajectory.COLUMNS`, shape ``(T,)``. There is no
        controller: ``u = u_f = u_c = u_act``, ``f = fhat = 0``, the reference is zero and
        the estimate equals the plant state.
    """
    from ftc.model.ts import PAPER_R

    params = params or Params()
    R = PAPER_R if R is None else np.asarray(R, dtype=float).reshape(4, -1)
    u_act = np.asarray(u_act, dtype=float)
    T = u_act.shape[0]
    d = np.zeros(T) if d is None else np.asarray(d, dtype=float)
    d2 = d.reshape(T, -1)
    m = model if model is not None else load_model(params, PlantSettings(timestep=dt))
    plant = BatchPlant([m])
    qfrc = disturbance_qfrc(R, d2, params.Jm, params.Jl)
    inc_q = position_increment(R, d2, dt)[:, list(POSITION_ROWS)]
    qpos = X_FROM_FULLPHYSICS[list(POSITION_ROWS)]  # where theta_m, theta_l sit in the state
    state = fullphysics_from_x(np.zeros(4) if x0 is None else np.asarray(x0, dtype=float))
    X = np.empty((T, 4))
    for k in range(T):
        X[k] = state[0, X_FROM_FULLPHYSICS]
        state = plant.step(state, u_act[k : k + 1], qfrc[k : k + 1])
        state[:, qpos] += inc_q[k]
    ts = build_ts_model(params)
    xi = ts.xi(X)
    mu = ts.memberships_from_xi(xi)
    traj: dict[str, np.ndarray] = {"t": np.arange(T) * dt}
    for i, s in enumerate(STATE):
        traj[s] = X[:, i].copy()
        traj[f"ref_{s}"] = np.zeros(T)
        traj[f"est_{s}"] = X[:, i].copy()
    traj.update(
        u=u_act.copy(),
        u_f=u_act.copy(),
        u_c=u_act.copy(),
        u_act=u_act.copy(),
        f=np.zeros(T),
        fhat=np.zeros(T),
        d=d.copy(),
        xi=xi,
        mu_1=mu[:, 0],
        mu_2=mu[:, 1],
        in_sector=ts.in_sector(X).astype(float),
    )
    return traj
