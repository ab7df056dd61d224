"""Model-mismatch statistics between a T-S design model and the MuJoCo plant.

For one run (or a batch of runs) given as a trajectory table (:mod:`ftc.trajectory`)
this module measures how far a two-rule T-S model (:func:`ftc.ts.build_ts_model`,
memberships clipped to [0, 1]) is from what the MuJoCo plant actually did:

(i) **shadow simulation**: the T-S model is simulated with classical RK4 at the run's
    ``dt`` from the plant's initial state, under the same applied actuator input
    ``u_act`` (held over each step) and the same disturbance ``d``, realised exactly as
    the plant realises it (:mod:`ftc.disturbance`: the velocity rows of ``R d`` as an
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

The shadow simulation is sequential in time. It runs as one generated straight-line
Python loop over floats (about 3 us per step, 0.2 s for 60,000 steps) for a single run,
and, for a batch of ``B`` runs, as one loop over time of numpy operations on arrays of
shape ``(B,)`` (about 1 us per run-step for B >= 64).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, cast

import mujoco
import numpy as np

from ftc import FTCError
from ftc.disturbance import POSITION_ROWS, VELOCITY_ROWS, disturbance_qfrc, position_increment
from ftc.params import Params
from ftc.plant import PlantSettings, get_x, load_model, set_x
from ftc.trajectory import STATE
from ftc.ts import TSModel, build_ts_model, sinc

#: Batches at least this large use the numpy (batch-axis) shadow simulation.
BATCH_THRESHOLD = 32

#: Keys of the series returned by :func:`mismatch_stats` for the plant-parameter model;
#: the design-model series carry the prefix ``"design/"``.
SERIES_KINDS = ("shadow", "residual")


# --------------------------------------------------------------------------------------
# Generated RK4 kernels
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Kernels:
    """RK4 step functions of one T-S model, generated as straight-line Python code.

    Attributes
    ----------
    shadow_scalar
        ``shadow_scalar(x0, cols, dt) -> (rows, k_stop)``: simulate one run. ``x0`` is a
        tuple of n floats, ``cols`` a list of per-step lists: the p inputs, then the
        velocity-row accelerations, then the position-row increments. Returns the list of
        visited state tuples (initial state first) and the number of steps taken before a
        non-finite state stopped the run (the column length when none did).
    shadow_batch
        ``shadow_batch(x0, cols, dt, outs)``: simulate a batch. ``x0`` is a list of n arrays
        ``(B,)``, ``cols`` a list of arrays ``(T - 1, B)`` in the order of ``shadow_scalar``,
        ``outs`` a list of n arrays ``(T, B)`` whose rows 1.. are written (row 0 is left to
        the caller).
    step_array
        ``step_array(x, u, g, q, dt) -> x_next``: one RK4 step for arrays of states
        ``(..., n)``, inputs ``(..., p)``, accelerations ``(..., n_vel)`` and increments
        ``(..., n_pos)``, vectorised over the leading axes.
    source
        The generated source code (for inspection and debugging).
    """

    shadow_scalar: Callable[..., tuple[list[tuple[float, ...]], int]]
    shadow_batch: Callable[..., None]
    step_array: Callable[..., np.ndarray]
    source: str


def _coef(a: float, da: float) -> str | None:
    """Expression of a blended matrix entry ``a + mu * da`` (None when identically zero)."""
    if a == 0.0 and da == 0.0:
        return None
    if da == 0.0:
        return repr(a)
    if a == 0.0:
        return f"(mu*{da!r})"
    return f"({a!r} + mu*{da!r})"


def _term(coef: str | None, var: str) -> str | None:
    if coef is None:
        return None
    if coef == "1.0":
        return var
    return f"{coef}*{var}"


def _rows(model: TSModel, z: list[str], u: list[str], g: dict[int, str]) -> list[str]:
    """Right-hand side expressions of the blended model for state names ``z``."""
    A2, dA = model.A[1], model.A[0] - model.A[1]
    B2, dB = model.B[1], model.B[0] - model.B[1]
    n, p = B2.shape
    exprs = []
    for i in range(n):
        maybe = [_term(_coef(float(A2[i, j]), float(dA[i, j])), z[j]) for j in range(n)]
        maybe += [_term(_coef(float(B2[i, j]), float(dB[i, j])), u[j]) for j in range(p)]
        terms = [t for t in maybe if t is not None]
        if i in g:
            terms.append(g[i])
        exprs.append(" + ".join(terms) if terms else "0.0")
    return exprs


def _generate(model: TSModel) -> Kernels:
    """Generate the scalar and array RK4 kernels of a two-vertex T-S model."""
    if model.n_vertices != 2:
        raise FTCError(f"mismatch statistics need a two-rule T-S model, got {model.n_vertices}")
    n, p = model.B.shape[1:]
    vel = [i for i in VELOCITY_ROWS if i < n]
    pos = [i for i in POSITION_ROWS if i < n]
    lo, hi = float(model.lo), float(model.hi)
    inv = 1.0 / (hi - lo)
    idx = model.premise.index
    fast_sinc = model.premise.fn is sinc
    ys = [f"y{i}" for i in range(n)]
    us = [f"u{j}" for j in range(p)]
    gs = {i: f"g{i}" for i in vel}
    stages = [("", 0.0), ("h2", 1), ("h2", 2), ("dt", 3)]

    def body(mode: str, indent: str) -> list[str]:
        lines: list[str] = []
        for s, (h, prev) in enumerate(stages, start=1):
            if s == 1:
                z = ys
            else:
                z = [f"z{s}_{i}" for i in range(n)]
                for i in range(n):
                    lines.append(f"{z[i]} = y{i} + {h}*k{prev}_{i}")
            if mode == "scalar":
                zi = z[idx]
                if fast_sinc:
                    lines.append(f"xi = sin({zi})/{zi} if {zi} != 0.0 else 1.0")
                else:
                    lines.append(f"xi = float(fn({zi}))")
                lines.append(f"xi = {hi!r} if xi > {hi!r} else ({lo!r} if xi < {lo!r} else xi)")
            else:
                lines.append(f"xi = minimum(maximum(fn({z[idx]}), {lo!r}), {hi!r})")
            lines.append(f"mu = (xi - {lo!r})*{inv!r}")
            for i, e in enumerate(_rows(model, z, us, gs)):
                lines.append(f"k{s}_{i} = {e}")
        for i in range(n):
            inc = f" + q{i}" if i in pos else ""
            lines.append(f"n{i} = y{i} + h6*(k1_{i} + 2.0*k2_{i} + 2.0*k3_{i} + k4_{i}){inc}")
        return [indent + line for line in lines]

    loop_vars = [*us, *gs.values(), *(f"q{i}" for i in pos)]
    src = ["def shadow_scalar(x0, cols, dt):"]
    src.append("    h2 = 0.5*dt; h6 = dt/6.0")
    src.append(f"    {', '.join(ys)} = x0")
    src.append("    rows = [tuple(x0)]; append = rows.append; k = 0")
    src.append(f"    for {', '.join(loop_vars)} in zip(*cols):")
    src += body("scalar", "        ")
    src.append(f"        s = {' + '.join(f'n{i}' for i in range(n))}")
    src.append("        if s - s != 0.0:")
    src.append("            break")
    src.append(f"        {', '.join(ys)} = {', '.join(f'n{i}' for i in range(n))}")
    src.append(f"        append(({', '.join(ys)}))")
    src.append("        k += 1")
    src.append("    return rows, k")
    src.append("")
    src.append("def shadow_batch(x0, cols, dt, outs):")
    src.append("    h2 = 0.5*dt; h6 = dt/6.0")
    src.append(f"    {', '.join(ys)} = x0")
    src.append(f"    for k, ({', '.join(loop_vars)}) in enumerate(zip(*cols), start=1):")
    src += body("array", "        ")
    src.append(f"        {', '.join(ys)} = {', '.join(f'n{i}' for i in range(n))}")
    src += [f"        outs[{i}][k] = y{i}" for i in range(n)]
    src.append("")
    src.append("def step_array(x, u, g, q, dt):")
    src.append("    h2 = 0.5*dt; h6 = dt/6.0")
    src += [f"    y{i} = x[..., {i}]" for i in range(n)]
    src += [f"    u{j} = u[..., {j}]" for j in range(p)]
    src += [f"    g{i} = g[..., {c}]" for c, i in enumerate(vel)]
    src += [f"    q{i} = q[..., {c}]" for c, i in enumerate(pos)]
    src += body("array", "    ")
    src.append(f"    return stack([{', '.join(f'n{i}' for i in range(n))}], axis=-1)")
    source = "\n".join(src) + "\n"
    namespace: dict[str, Any] = {
        "sin": math.sin,
        "fn": model.premise.fn,
        "minimum": np.minimum,
        "maximum": np.maximum,
        "stack": _stack_broadcast,
    }
    exec(compile(source, "<ftc.mismatch generated kernels>", "exec"), namespace)
    return Kernels(
        namespace["shadow_scalar"], namespace["shadow_batch"], namespace["step_array"], source
    )


def _stack_broadcast(arrs: list[Any], axis: int) -> np.ndarray:
    """np.stack after broadcasting (a row that is a constant expression is a scalar)."""
    return np.stack(np.broadcast_arrays(*arrs), axis=axis)


@lru_cache(maxsize=64)
def _kernels_for(params: Params) -> Kernels:
    return _generate(build_ts_model(params))


def kernels(model: TSModel | Params) -> Kernels:
    """RK4 kernels of a T-S model (cached when given by its parameters)."""
    if isinstance(model, Params):
        return _kernels_for(model)
    return _generate(model)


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
        Trajectory table (:data:`ftc.trajectory.COLUMNS`); uses the state columns,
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
        :func:`ftc.ts.printed_ts_model` for the paper's gains). When given and different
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

    The plant is driven exactly as the simulation engine drives it: ``ctrl = u_act[k]``
    and ``qfrc_applied`` from :func:`ftc.disturbance.disturbance_qfrc` held over step k,
    then :func:`ftc.disturbance.position_increment` added to the positions.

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
        Every column of :data:`ftc.trajectory.COLUMNS`, shape ``(T,)``. There is no
        controller: ``u = u_f = u_act``, ``f = fhat = 0``, the reference is zero and the
        estimate equals the plant state.
    """
    from ftc.ts import PAPER_R

    params = params or Params()
    R = PAPER_R if R is None else np.asarray(R, dtype=float).reshape(4, -1)
    u_act = np.asarray(u_act, dtype=float)
    T = u_act.shape[0]
    d = np.zeros(T) if d is None else np.asarray(d, dtype=float)
    d2 = d.reshape(T, -1)
    m = model if model is not None else load_model(params, PlantSettings(timestep=dt))
    data = mujoco.MjData(m)
    set_x(data, np.zeros(4) if x0 is None else np.asarray(x0, dtype=float))
    qfrc = disturbance_qfrc(R, d2, params.Jm, params.Jl)
    incx = position_increment(R, d2, dt)
    inc_q = incx[:, list(POSITION_ROWS)]
    X = np.empty((T, 4))
    uu = u_act.tolist()
    for k in range(T):
        X[k] = get_x(data)
        data.ctrl[0] = uu[k]
        data.qfrc_applied[:] = qfrc[k]
        mujoco.mj_step(m, data)
        data.qpos[:] += inc_q[k]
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
