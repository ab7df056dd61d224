"""The batched closed-loop engine: MuJoCo plant + reference model + observer + PID-FTTC.

One call runs a batch of scenarios together. Each control step (= one physics step):

1. measure ``y = C x (+ noise)``; memberships from the measured link angle (clipped
   outside the sector, and the time out of sector counted);
2. observer output ``xhat = z + T2 y``, ``e_y = y - C xhat``; fault estimate by the exact
   discrete sum of (7): ``fhat += Gamma Phi ((e_y[k] - e_y[k-1]) + sigma dt e_y[k-1])``;
3. control law (8) with the D term's algebraic loop solved exactly (see
   :func:`control_law`), or ``u_f = u`` with the controller off;
4. the actuator model (faults, saturation), the disturbance split of
   :mod:`ftc.disturbance`, one MuJoCo step for the whole batch (``mujoco.rollout``);
5. RK4 updates of the reference model (5) and observer state (7) with inputs held, and
   the integral state ``x_I += dt H_int e_yr``.

Metrics accumulate online (:mod:`ftc.metrics`), so memory does not grow with the run
unless the full trajectory is requested.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ftc.closedloop import LoopMatrices, blend, matvec, rk4_affine, solve_p
from ftc.disturbance import disturbance_qfrc, position_increment
from ftc.faults import ActuatorArrays
from ftc.metrics import MetricAccumulator
from ftc.plant import X_FROM_FULLPHYSICS, BatchPlant, fullphysics_from_x
from ftc.trajectory import COLUMNS, EST_COLUMNS, REF_COLUMNS, STATE_COLUMNS

#: A run is stopped and marked diverged when a state leaves these bounds (or is NaN).
ANGLE_BOUND = 100.0  # rad
RATE_BOUND = 1.0e3  # rad/s

_XI = X_FROM_FULLPHYSICS
_QPOS = np.array([1, 2])  # theta_m, theta_l in the full-physics state


@dataclass
class BatchInputs:
    """Everything the engine needs for a batch of B scenarios, as plain arrays."""

    plant: BatchPlant
    mats: LoopMatrices
    R: np.ndarray  # (n, q) disturbance distribution, shared
    Jm: np.ndarray  # (B,) plant rotor inertias (for the disturbance torques)
    Jl: np.ndarray  # (B,)
    u: np.ndarray  # (B, T) nominal input
    d: np.ndarray  # (B, T, q) disturbance
    noise: np.ndarray | None  # (B, T, m) or None
    actuator: ActuatorArrays
    controller_on: np.ndarray  # (B,) bool
    derivative: np.ndarray  # (B,) of "model" | "ideal" | "filtered"
    tau: np.ndarray  # (B,) derivative filter time constant
    dt: float
    window_start: np.ndarray  # (B,)
    x0: np.ndarray = field(default_factory=lambda: np.zeros((1, 4)))


@dataclass
class BatchOutput:
    metrics: list[dict[str, float]]
    diverged_at: np.ndarray  # (B,), NaN when the run completed
    trajectory: dict[str, np.ndarray] | None  # columns (B, T) when recorded


def control_law(
    mats: LoopMatrices,
    mu: np.ndarray,
    eyr: np.ndarray,
    xI: np.ndarray,
    fhat: np.ndarray,
    deriv_rhs: np.ndarray,
    deriv_gain: np.ndarray,
) -> np.ndarray:
    """v = u_f - u of (8), with the derivative term's algebraic loop solved exactly.

    The derivative estimate is affine in v: ``e_yr' = deriv_rhs - deriv_gain v`` (B, m)
    with ``deriv_gain`` (B, m, p). Then
    ``(I + K_D deriv_gain) v = K_P e_yr + K_I x_I - K_f fhat + K_D deriv_rhs``,
    solvable iff Assumption 4 holds (checked once before the run).
    """
    KP, KI, KD, Kf = (blend(getattr(mats, k), mu) for k in ("KP", "KI", "KD", "Kf"))
    rhs = matvec(KP, eyr) + matvec(KI, xI) - matvec(Kf, fhat) + matvec(KD, deriv_rhs)
    lhs = np.eye(KP.shape[1]) + KD @ deriv_gain
    return solve_p(lhs, rhs)


def run_batch(inp: BatchInputs, record: bool = False) -> BatchOutput:
    """Run the closed loop for every scenario of the batch; see the module docstring."""
    mats, dt = inp.mats, inp.dt
    B, T = inp.u.shape
    C = mats.C
    m, n = C.shape
    p = mats.Bm.shape[-1]
    mats.check_assumption4()

    x0 = np.broadcast_to(inp.x0, (B, n)).astype(float)
    state = fullphysics_from_x(x0)
    xr = x0.copy()
    z = x0 - matvec(mats.T2, x0 @ C.T)  # observer starts at the true state: xhat(0) = x(0)
    fhat = np.zeros((B, p))
    xI = np.zeros((B, mats.H.shape[1]))
    w_filt = np.zeros((B, m))
    eyr_prev = None
    ey_prev = None
    phi_prev = None
    held = np.zeros(B)
    was_stuck = np.zeros(B, dtype=bool)
    alive = np.ones(B, dtype=bool)
    diverged_at = np.full(B, np.nan)
    on = inp.controller_on
    use_ideal = inp.derivative == "ideal"
    use_filtered = inp.derivative == "filtered"
    any_special = bool(use_ideal.any() or use_filtered.any())
    R = inp.R
    Rd_all = inp.d @ R.T  # (B, T, n)
    t_grid = np.arange(T) * dt
    acc = MetricAccumulator(B, C, inp.window_start, dt)
    traj = {k: np.full((B, T), np.nan) for k in COLUMNS} if record else None

    for k in range(T):
        t = t_grid[k]
        x = state[:, _XI]
        y_true = x @ C.T
        y = y_true if inp.noise is None else y_true + inp.noise[:, k]
        theta_l = y[:, 2]
        xi = np.sinc(theta_l / np.pi)
        in_sector = np.abs(theta_l) <= np.pi / 2
        mu1 = (np.clip(xi, mats.lo, mats.hi) - mats.lo) / (mats.hi - mats.lo)
        mu = np.stack([mu1, 1.0 - mu1], axis=1)

        xhat = z + matvec(mats.T2, y)
        ey = y - xhat @ C.T
        if ey_prev is not None:
            fhat = fhat + matvec(
                mats.Gamma, matvec(phi_prev, (ey - ey_prev) + mats.sigma[:, None] * dt * ey_prev)
            )
        phi = blend(mats.Phi, mu)

        A = blend(mats.A, mu)
        Bb = blend(mats.Bm, mu)
        u = inp.u[:, k]
        Bu = matvec(Bb, u[:, None])
        xr_dot = matvec(A, xr) + Bu
        eyr = xr @ C.T - y
        CB = C @ Bb  # (B, m, p)

        # derivative estimate e_yr' = rhs - gain v  (model-based, the default)
        rhs = (xr_dot - matvec(A, xhat) - matvec(Bb, fhat + u[:, None])) @ C.T
        gain = CB
        if any_special:
            a_gain = inp.actuator.gain[:, k]
            rhs_ideal = (
                xr_dot
                - matvec(A, x)
                - matvec(Bb, a_gain[:, None] * u[:, None] + inp.actuator.add[:, k, None])
                - Rd_all[:, k]
            ) @ C.T
            rhs = np.where(use_ideal[:, None], rhs_ideal, rhs)
            gain = np.where(use_ideal[:, None, None], CB * a_gain[:, None, None], gain)
            if eyr_prev is not None:
                w_filt = (inp.tau[:, None] * w_filt + (eyr - eyr_prev)) / (inp.tau[:, None] + dt)
            rhs = np.where(use_filtered[:, None], w_filt, rhs)
            gain = np.where(use_filtered[:, None, None], 0.0, gain)
        v = control_law(mats, mu, eyr, xI, fhat, rhs, gain)
        u_f = u + np.where(on, v[:, 0], 0.0)

        stuck_now = inp.actuator.stuck[:, k]
        onset = stuck_now & ~was_stuck
        if onset.any():
            sv = inp.actuator.stuck_value[:, k]
            held = np.where(onset, np.where(np.isnan(sv), u_f, sv), held)
        was_stuck = stuck_now
        u_act = inp.actuator.apply(k, u_f, held)

        d_k = inp.d[:, k]
        qfrc = disturbance_qfrc(R, d_k, inp.Jm, inp.Jl)
        if record:
            row = traj
            row["t"][:, k] = t
            for j, name in enumerate(STATE_COLUMNS):
                row[name][:, k] = x[:, j]
                row[REF_COLUMNS[j]][:, k] = xr[:, j]
                row[EST_COLUMNS[j]][:, k] = xhat[:, j]
            row["u"][:, k] = u
            row["u_f"][:, k] = u_f
            row["u_act"][:, k] = u_act
            row["f"][:, k] = u_act - u_f
            row["fhat"][:, k] = fhat[:, 0]
            row["d"][:, k] = d_k[:, 0]
            row["xi"][:, k] = xi
            row["mu_1"][:, k] = mu[:, 0]
            row["mu_2"][:, k] = mu[:, 1]
            row["in_sector"][:, k] = in_sector
        acc.add(k, t, alive, x, xr, xhat, u, u_f, u_act, fhat, in_sector)

        new_state = inp.plant.step(state, u_act, qfrc)
        new_state[:, _QPOS] += position_increment(R, d_k, dt)[:, [0, 2]]

        xr = rk4_affine(A, Bu, xr, dt)
        Nb = blend(mats.N, mu)
        c_obs = (
            matvec(blend(mats.G, mu), u_f[:, None])
            + matvec(blend(mats.L, mu), y)
            + matvec(blend(mats.F, mu), fhat)
        )
        z = rk4_affine(Nb, c_obs, z, dt)
        xI = xI + dt * matvec(mats.H, eyr)
        ey_prev, phi_prev, eyr_prev = ey, phi, eyr

        xn = new_state[:, _XI]
        bad = (
            ~(
                np.isfinite(xn).all(axis=1)
                & (np.abs(xn[:, [0, 2]]) <= ANGLE_BOUND).all(axis=1)
                & (np.abs(xn[:, [1, 3]]) <= RATE_BOUND).all(axis=1)
                & np.isfinite(z).all(axis=1)
                & np.isfinite(fhat).all(axis=1)
            )
            & alive
        )
        if bad.any():
            diverged_at[bad] = t + dt
            alive &= ~bad
            # freeze diverged runs at rest so MuJoCo never sees non-finite numbers
            new_state[bad] = 0.0
            for arr in (xr, z, fhat, xI, w_filt):
                arr[bad] = 0.0
            if ey_prev is not None:
                ey_prev[bad] = 0.0
        state = new_state.copy()

    if record:
        dead = ~np.isnan(diverged_at)
        for b in np.flatnonzero(dead):
            kdead = int(round(diverged_at[b] / dt))
            for col in traj.values():
                col[b, kdead:] = np.nan
            traj["t"][b] = t_grid
    return BatchOutput(acc.results(diverged_at), diverged_at, traj)
