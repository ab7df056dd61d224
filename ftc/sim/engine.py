"""The batched closed-loop engine: MuJoCo plant + reference model + observer + PID-FTTC.

One call runs a batch of scenarios together. The controller runs at the control instants
``t_k = k Ts``, ``Ts = N dt`` (:class:`Timing`; by default ``N = 1``, every physics step,
as in the paper's continuous-time loop) and holds its command in between; the plant and
the measurement are stepped at every physics step ``dt``. At a control instant:

1. measure ``y = C x (+ noise)`` (every physics step; the controller reads the one taken
   ``measurement_delay`` earlier through a :class:`ftc.sim.delay.DelayLine`); memberships
   from the measured link angle (clipped outside the sector, and the time out of sector
   counted);
2. observer output ``xhat = z + T2 y``, ``e_y = y - C xhat``; fault estimate by the exact
   sum of (7) over the step, ``fhat[k] = fhat[k-1] + Gamma Phi (e_y[k] - e_y[k-1]) +
   sigma Gamma Phi int e_y`` (no numerical derivative);
3. control law (8) with the D term's algebraic loop solved exactly (see
   :func:`run_numpy`), or ``u_f = u`` with the controller off;
4. (every physics step) the actuator model (faults, saturation) applied to the held
   command, received ``input_delay`` later (0 V before the first one arrives), the
   disturbance split of
   :mod:`ftc.model.disturbance`, one MuJoCo step for the whole batch
   (:class:`ftc.model.plant.BatchPlant`: ``mujoco.batch`` on one model with per-scenario
   parameter fields);
5. one RK4 step of size ``Ts`` (or the exact step, ``discretisation = "exact"``) of the
   reference model (5) and of the observer (7) with y, u and u_f held, the fault estimate
   coupled inside the step (``q = fhat - Gamma Phi e_y``), and the integral state
   ``x_I += Ts H_int e_yr``. The paper's loop is continuous-time: this is its
   implementation at the period, a departure documented in ``docs/timing.md``.

Metrics and trajectory rows stay per physics step (the estimates are the values held
since the last control instant).

With a voltage limit the limit-aware law of :mod:`ftc.control.antiwindup` runs (by
default): the command sent is ``u_c = sat_V(u_f)``, the observer and the fault estimate get
``u_c``, the integral state has back-calculation, the fault exceeding the actuator's
authority and a detected stuck actuator are recorded as events (:attr:`BatchOutput.events`);
without one ``u_c = u_f`` and the loop is the paper's law.

Two implementations of this loop, one result (within round-off, ``docs/speed.md``): the
compiled kernel (:mod:`ftc.sim.kernel`, one numba call per step for the batch) runs every
batch in its supported set, the numpy loop (:func:`run_numpy`) every other and is the
reference path the kernel is tested against; :func:`engine_path` is the rule.

Metrics accumulate online (:mod:`ftc.sim.metrics`) and the exogenous signals (input,
disturbance, noise, actuator model) arrive in windows of :data:`CHUNK` steps
(:class:`SignalSource`), so memory does not grow with the run unless the full trajectory
is requested.
"""

from __future__ import annotations

import os
import warnings
from collections.abc import Callable

import numpy as np

from ftc import FTCError
from ftc.control.antiwindup import StuckDetector, integral_step, saturate
from ftc.control.laws import (
    expm_affine,
    matvec,
    rk4_affine,
    software_matrix,
    solve_p,
)
from ftc.model.disturbance import disturbance_qfrc
from ftc.model.plant import X_FROM_FULLPHYSICS, fullphysics_from_x
from ftc.model.timers import timers_off
from ftc.sim.delay import DelayLine
from ftc.sim.loop_events import (
    AUTHORITY_GAP,
    MAX_AUTHORITY_EVENTS,
    authority_text,
    note_unlisted,
    stuck_text,
)
from ftc.sim.loop_io import (
    CHUNK,
    INTERNAL_STATES,
    ArraySignals,
    BatchInputs,
    BatchOutput,
    SignalChunk,
    SignalSource,
    Timing,
)
from ftc.sim.metrics import MetricAccumulator
from ftc.sim.sensor import measured_columns, output_states
from ftc.sim.stopping import ANGLE_BOUND, COMMAND_BOUND, RATE_BOUND, divergence_cause
from ftc.sim.trajectory import COLUMNS, MEASURED

#: The data of a call (:mod:`ftc.sim.loop_io`) is re-exported: callers import it from here.
__all__ = [
    "CHUNK", "ENGINE_ENV", "INTERNAL_STATES", "ArraySignals", "BatchInputs", "BatchOutput",
    "SignalChunk", "SignalSource", "Timing", "engine_path", "run_batch", "run_numpy",
]  # fmt: skip

_XI = X_FROM_FULLPHYSICS
_QPOS = np.array([1, 2])  # theta_m, theta_l in the full-physics state


#: The environment variable that forces the engine's path (:func:`engine_path`):
#: ``numpy`` or ``kernel`` (for debugging and the tests).
ENGINE_ENV = "FTC_ENGINE"
_warned_no_numba: list[bool] = []


def engine_path(inp: BatchInputs) -> str:
    """Which loop runs batch ``inp``: ``"kernel"`` (the compiled loop of
    :mod:`ftc.sim.kernel`) when every run of the batch is in its supported set
    (:func:`ftc.sim.kernel.supported`), else ``"numpy"`` (:func:`run_numpy`).

    ``FTC_ENGINE=numpy`` or ``FTC_ENGINE=kernel`` in the environment forces a path; forcing
    the kernel on a batch it does not support, or without numba, is an FTCError. Without
    numba (a declared dependency) the numpy loop runs, with one warning per process.
    """
    from ftc.sim import kernel

    forced = os.environ.get(ENGINE_ENV, "")
    if forced not in ("", "numpy", "kernel"):
        raise FTCError(f"{ENGINE_ENV}={forced!r}: expected 'numpy' or 'kernel'")
    if forced == "numpy":
        return "numpy"
    why = kernel.supported(inp)
    if forced == "kernel":
        if why:
            raise FTCError(f"{ENGINE_ENV}=kernel: the compiled engine supports {why}")
        if not kernel.available():
            raise FTCError(f"{ENGINE_ENV}=kernel: numba cannot be imported")
        return "kernel"
    if why:
        return "numpy"
    if not kernel.available():
        if not _warned_no_numba:
            _warned_no_numba.append(True)
            warnings.warn("numba cannot be imported: the engine runs its numpy loop (slower)",
                          RuntimeWarning, stacklevel=2)  # fmt: skip
        return "numpy"
    return "kernel"


def run_batch(
    inp: BatchInputs,
    record: bool = False,
    record_every: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> BatchOutput:
    """Run the closed loop for every scenario of the batch; see the module docstring.

    The compiled kernel (:func:`ftc.sim.kernel.run_kernel`) runs the batch when
    :func:`engine_path` says so, else the numpy loop (:func:`run_numpy`); both take these
    arguments and give the same result within round-off (``docs/speed.md``). Either runs
    with MuJoCo's profiler timers off (:func:`ftc.model.timers.timers_off`: the same
    physics, 40 % less time per MuJoCo step of this plant).
    """
    if engine_path(inp) == "kernel":
        from ftc.sim.kernel import run_kernel

        return run_kernel(inp, record, record_every, progress)
    return run_numpy(inp, record, record_every, progress)


@timers_off()
def run_numpy(
    inp: BatchInputs,
    record: bool = False,
    record_every: int = 1,
    progress: Callable[[int, int], None] | None = None,
) -> BatchOutput:
    """The closed loop in numpy over the batch axis: every configuration, and the
    reference path of the compiled kernel (which replaces it for the configurations
    :func:`ftc.sim.kernel.supported` lists; the two are kept equal by
    ``tests/test_kernel.py``).

    With ``record`` the trajectory is kept, every ``record_every``-th step (metrics are
    always accumulated at every step). ``progress(k, alive)`` is called at the start of
    every signal window (every :data:`CHUNK` steps) with the step reached and the number
    of runs still in flight (:class:`ftc.progress.BatchTracker`).

    The derivative estimate used by the D term is affine in ``v = u_f - u``:
    ``e_yr' = rhs - gain v``. Its algebraic loop is then solved exactly,
    ``(I + K_D gain) v = K_P e_yr + K_I x_I - K_f fhat + K_D rhs``, which is solvable iff
    Assumption 4 holds (checked once before the run). ``rhs``/``gain`` per variant:

    * ``model`` (default, causal): the T-S model at the estimated state with the fault
      estimate, ``rhs = C (x_r' - A xhat - B (u + fhat))``, ``gain = C B``;
    * ``ideal`` (the paper's analysis, (16)-(18); not causal): the true state, fault and
      disturbance, ``rhs = C (x_r' - A x - B (a u + b) - R d)``, ``gain = a C B`` for the
      actuator model ``u_act = a u_f + b`` (saturation and stuck windows ignored here);
    * ``filtered``: a first-order filtered difference of the measured e_yr
      (time constant ``tau``), ``gain = 0``.

    At a control period ``Ts`` all three are evaluated at the control instants: ``model``
    unchanged, ``ideal`` with the true state, fault and disturbance at ``t_k`` (not the
    delayed measurement), ``filtered`` as the backward-Euler filter at ``Ts``,
    ``w_k = (tau w_{k-1} + e_yr[k] - e_yr[k-1]) / (tau + Ts)`` (``docs/timing.md``).
    """
    mats, dt = inp.mats, inp.dt
    src = inp.source()
    B, T = inp.Jm.shape[0], src.steps
    C = mats.C
    m, n = C.shape
    p = mats.B_all.shape[-1]
    mats.check_assumption4()
    plant = inp.plant

    x0 = np.broadcast_to(inp.x0, (B, n)).astype(float)
    state = fullphysics_from_x(x0)
    # stacked software state [x_r; z]; the observer starts at the true state
    # software state [x_r; z; q]: reference model, observer, and q = fhat - Gamma Phi e_y
    w = np.concatenate([x0, x0 - matvec(mats.T2, x0 @ C.T), np.zeros((B, p))], axis=1)
    ICT2 = np.eye(m) - C @ mats.T2  # e_y = (I - C T2) y - C z
    GPhiC = np.empty((B, p, n))
    Mfull = np.zeros((B, 2 * n + p, 2 * n + p))
    xI = np.zeros((B, mats.H.shape[1]))
    w_filt = np.zeros((B, m))
    eyr_prev = gphi_prev = None
    held = np.zeros(B)
    # the limit-aware law (docs/closed_loop.md, "Actuator limits")
    aw = np.zeros(B, dtype=bool) if inp.anti_windup is None else inp.anti_windup.astype(bool)
    aw &= inp.controller_on.astype(bool)
    any_aw = bool(aw.any())
    nI = mats.H.shape[1]
    E_aw = mats.E_aw if mats.E_aw is not None else np.zeros((B, nI, p))
    frozen = np.zeros(B, dtype=bool)  # stuck detected: adaptation, integral frozen, u_c held
    any_frozen = False
    s_hold = np.zeros(B)
    last_exceed = np.full(B, -np.inf)
    n_exceed = np.zeros(B, dtype=int)
    events: list[list[tuple[float, str, str]]] = [[] for _ in range(B)]
    detector: StuckDetector | None = None
    no_run = np.zeros(B, dtype=bool)
    internal_max = np.zeros((B, 3 * n + 2 * p + nI + m))
    was_stuck = np.zeros(B, dtype=bool)
    alive = np.ones(B, dtype=bool)
    all_alive = True
    diverged_at = np.full(B, np.nan)
    causes = [""] * B
    on = inp.controller_on.astype(float)
    use_ideal = inp.derivative == "ideal"
    use_filtered = inp.derivative == "filtered"
    any_special = bool(use_ideal.any() or use_filtered.any())
    R = inp.R
    R_pos = dt * R[[0, 2]]  # position rows of R d, realised as per-step increments
    J = np.stack([inp.Jm, inp.Jl], axis=-1)[:, None, :]  # (B, 1, 2)
    bound = np.array([ANGLE_BOUND, RATE_BOUND, ANGLE_BOUND, RATE_BOUND])
    eye_p = np.eye(p)
    premise, memberships = mats.model.premise.fn, mats.model.memberships_from_xi
    mu = np.empty((B, 2))
    acc = MetricAccumulator(B, C, inp.window_start, dt, T * dt, inp.fault_map)
    sensing = inp.sensing
    if sensing is not None:
        acc.detection = sensing.results
    y_of = output_states(C)
    every = max(1, int(record_every))
    rows = np.full((B, -(-T // every), len(COLUMNS) + len(MEASURED)), np.nan) if record else None
    # the control period Ts = N dt and the delays in physics steps (docs/timing.md)
    N, d_y, d_u = inp.timing.period_steps, inp.timing.measurement_steps, inp.timing.input_steps
    Ts = N * dt
    exact = inp.timing.discretisation == "exact"
    y_line: DelayLine | None = None
    u_line = DelayLine(d_u, np.zeros((2, B))) if d_u else None  # [u_c; u], 0 V before

    # diverging runs produce inf/NaN for one step before they are frozen; that is expected
    err_state = np.seterr(over="ignore", invalid="ignore")
    k0 = k1 = 0
    for k in range(T):
        if k == k1:  # the next window of the exogenous signals
            k0, k1 = k, min(k + CHUNK, T)
            if progress is not None:
                progress(k, int(alive.sum()))
            ch = src.chunk(k0, k1)
            t_grid = np.arange(k0, k1) * dt
            # the disturbance's torques and position increments, every step of the window
            qfrc_w = disturbance_qfrc(R, ch.d, J[..., 0], J[..., 1])
            inc_w = ch.d @ R_pos.T
        j = k - k0
        t = t_grid[j]
        x = state[:, _XI]
        if sensing is not None:  # triggered actuator faults (docs/sensing.md)
            sensing.trigger(t, x, ch.actuator, j)
        y = x @ C.T if ch.noise is None else x @ C.T + ch.noise[:, j]
        y_meas = y
        if sensing is not None:  # sensor faults: y_meas, and y with NaN held (docs/sensing.md)
            y_meas, y = sensing.measure(k, t, y, x)
        if d_y:  # the controller reads the measurement taken d_y steps earlier
            if y_line is None:  # before the first one arrives: the measurement at t = 0
                y_line = DelayLine(d_y, y)
            y = y_line.push(y)
        control = k % N == 0  # a control instant t_k: the software runs, else it holds
        if control:
            theta_l = y[:, 2]
            xi = premise(theta_l)
            memberships(xi, out=mu)
            bl = mats.blend(mu)

            xr, z = w[:, :n], w[:, n : 2 * n]
            xhat = z + matvec(mats.T2, y)
            ey = y - xhat @ C.T
            # fault estimate, the exact sum of (7) over the last period (docs/closed_loop.md)
            fhat = w[:, 2 * n :] + (matvec(gphi_prev, ey) if gphi_prev is not None else 0.0)
            if any_frozen:  # a stuck actuator: the fault estimate is frozen at 0 (u_c = s held)
                fhat = np.where(frozen[:, None], 0.0, fhat)
            eyr = xr @ C.T - y
            u = ch.u[:, j]

            # x_r' is the first RK4 stage of the reference block
            c_ref = bl.Bm[:, :, 0] * u[:, None]
            xr_dot = matvec(bl.A, xr) + c_ref
            CB = C @ bl.Bm  # (B, m, p)
            rhs = (xr_dot - matvec(bl.A, xhat) - matvec(bl.Bm, fhat + u[:, None])) @ C.T
            gain = CB
            if any_special:
                a, b_add = ch.actuator.gain[:, j], ch.actuator.add[:, j]
                ideal = xr_dot - matvec(bl.A, x) - bl.Bm[:, :, 0] * (a * u + b_add)[:, None]
                ideal -= ch.d[:, j] @ R.T
                rhs = np.where(use_ideal[:, None], ideal @ C.T, rhs)
                gain = np.where(use_ideal[:, None, None], CB * a[:, None, None], gain)
                if eyr_prev is not None:
                    tau = inp.tau[:, None]
                    w_filt = (tau * w_filt + (eyr - eyr_prev)) / (tau + Ts)
                rhs = np.where(use_filtered[:, None], w_filt, rhs)
                gain = np.where(use_filtered[:, None, None], 0.0, gain)
            KD = bl.K[:, :, -m:]
            sig = np.concatenate([eyr, xI, fhat, rhs], axis=1)
            v = solve_p(eye_p + KD @ gain, matvec(bl.K, sig))
            u_f = u + on * v[:, 0]
            u_c = u_f  # the command sent: u_f itself in the paper's law
            exceeded = saturated = no_run
            if any_aw:
                limit = ch.actuator.limit
                u_c = saturate(u_f, limit, aw)
                if any_frozen:
                    u_c = np.where(frozen, s_hold, u_c)
                # authority: the input and the fault compensation need |u - Kf fhat| > V
                need = u + matvec(bl.K[:, :, m + nI : m + nI + p], fhat)[:, 0]
                exceeded = aw & alive & (np.abs(need) > limit)
                saturated = aw & alive & (np.abs(u_f) > limit)
                for b in np.flatnonzero(exceeded & (t - last_exceed > AUTHORITY_GAP)):
                    n_exceed[b] += 1
                    if n_exceed[b] <= MAX_AUTHORITY_EVENTS:
                        events[b].append((float(t), "WARN",
                                          authority_text(abs(need[b]), limit[b])))
                last_exceed = np.where(exceeded, t, last_exceed)
                if detector is None:
                    detector = StuckDetector(B, Ts, aw, limit)
                new = detector.update(t, u, u_c + fhat[:, 0], alive)
                for b in np.flatnonzero(new):
                    v_s = detector.stuck_value[b]
                    events[b].append((float(t), "ERROR", stuck_text(v_s, float(t))))
                if new.any():  # from the next control instant on
                    frozen |= new
                    any_frozen = True
                    s_hold = np.where(new, detector.stuck_value, s_hold)

        # the command the actuator receives: u_c held (ZOH), d_u steps late (0 V before)
        u_cmd, u_in = (u_c, u) if u_line is None else u_line.push(np.stack([u_c, u]))
        stuck_now = ch.actuator.stuck[:, j]
        if stuck_now.any() or was_stuck.any():
            onset = stuck_now & ~was_stuck
            sv = ch.actuator.stuck_value[:, j]
            held = np.where(onset, np.where(np.isnan(sv), u_cmd, sv), held)
            was_stuck = stuck_now
        u_act = ch.actuator.apply(j, np.where(alive, u_cmd, 0.0), held)

        if rows is not None and k % every == 0:  # rows is None unless record
            rows[:, k // every] = np.concatenate(
                [np.full((B, 1), t), x, xr, xhat,
                 np.stack([u, u_f, u_act, u_act - u_cmd, fhat[:, 0], ch.d[:, j, 0], xi], axis=1),
                 mu, (np.abs(theta_l) <= np.pi / 2)[:, None], u_c[:, None],
                 measured_columns(y_meas, y_of)],
                axis=1,
            )  # fmt: skip
        if sensing is not None:
            sensing.observe(t, alive, ey, fhat)
        acc.add(t, alive, x, xr, xhat, u_in, u_cmd, u_act, fhat, theta_l)
        acc.add_limits(dt, alive, exceeded, saturated, u_f, fhat)
        if control:  # the software states only change at the control instants
            internal = np.abs(np.concatenate([w, xI, w_filt, fhat, xhat], axis=1))
            np.maximum(internal_max, np.where(alive[:, None], internal, 0.0), out=internal_max)

        # a stopped run's plant gets no input (a fault would keep MuJoCo resetting it)
        u_plant = u_act if all_alive else np.where(alive, u_act, 0.0)
        new_state = plant.step(state, u_plant, qfrc_w[:, j])
        new_state[:, _QPOS] += inc_w[:, j]

        if control:
            # [x_r; z; q] over the period Ts with y, u, u_c held and fhat = q + Gamma Phi
            # e_y(z): z' = N z + G u_c + L y + F fhat, q' = sigma Gamma Phi e_y(z) (u_c = u_f
            # in the paper's law); a run with a stuck actuator detected has fhat frozen at 0
            F = bl.Cin[:, n:, -p:]
            sigma = mats.sigma
            np.matmul(bl.GPhi, C, out=GPhiC)
            ey_y = matvec(bl.GPhi, matvec(ICT2, y))  # Gamma Phi (I - C T2) y
            if any_frozen:
                keep = (~frozen).astype(float)
                F, sigma, ey_y = F * keep[:, None, None], sigma * keep, ey_y * keep[:, None]
            software_matrix(bl.M, F, GPhiC, sigma, out=Mfull)
            c_in = matvec(bl.Cin, np.concatenate([u[:, None], u_c[:, None], y, ey_y], axis=1))
            w[:, 2 * n :] = fhat - matvec(bl.GPhi, ey)  # q at the start of the period
            c = np.concatenate([c_in, sigma[:, None] * ey_y], axis=1)
            w = rk4_affine(Mfull, c, w, Ts) if not exact else expm_affine(Mfull, c, w, Ts)
            xI_new = integral_step(xI, eyr, (u_c - u_f)[:, None], mats.H, E_aw, Ts, aw & ~frozen)
            xI = np.where(frozen[:, None], xI, xI_new) if any_frozen else xI_new
            gphi_prev, eyr_prev = bl.GPhi, eyr

        ok = (np.abs(new_state[:, _XI]) <= bound).all(axis=1) & (np.abs(u_f) <= COMMAND_BOUND)
        # a non-finite number anywhere else: the actuator's output, the software states
        # [x_r; z; q] (reference model, observer, fault estimate), the integral and the
        # derivative filter (one sum each: NaN and inf survive it)
        finite = np.isfinite(u_act + w.sum(axis=1) + xI.sum(axis=1) + w_filt.sum(axis=1))
        ok &= finite
        if plant.unstable is not None:  # MuJoCo warned: it reset (or clipped) the plant
            ok &= ~plant.unstable
        bad = ~ok & alive  # NaN fails the comparisons too
        if bad.any():
            diverged_at[bad] = t + dt
            for b in np.flatnonzero(bad):
                causes[b] = divergence_cause(int(b), plant, new_state, u_f, finite)
            alive &= ~bad
            all_alive = False
            # freeze diverged runs at rest so MuJoCo never sees non-finite numbers
            new_state[bad] = 0.0
            for arr in (w, fhat, xI, w_filt):
                arr[bad] = 0.0
        state = new_state.copy()

    np.seterr(**err_state)
    traj = None
    if rows is not None:
        for b in np.flatnonzero(~np.isnan(diverged_at)):
            rows[b, -(-int(round(diverged_at[b] / dt)) // every) :, 1:] = np.nan
        traj = {name: rows[:, :, j] for j, name in enumerate((*COLUMNS, *MEASURED))}
    if detector is not None:
        acc.stuck_at, acc.stuck_value = detector.at, detector.stuck_value
    note_unlisted(events, n_exceed)
    return BatchOutput(
        acc.results(diverged_at), diverged_at, traj, causes, events, internal_max
    )
