"""The compiled closed loop: the engine's path for the configurations it supports.

:func:`run_kernel` runs the loop of :func:`ftc.sim.engine.run_batch` compiled by numba
(through :mod:`ftc.sim.compiled`: ``njit(cache=True)``, no fastmath, cached once per
machine). The per-run body, :func:`_run`, does everything the engine does per step but
the MuJoCo step, over a range of steps of one run: the measurement, the memberships, the
blend of the packed vertex matrices, the observer output and the fault estimate (the
exact sum of (7)), the law (8) with its algebraic loop solved exactly for ``p = 1``, the
actuator model (gain, offset, stuck windows, saturation), the RK4 step of
``[x_r; z; q]``, the integral ``x_I``, the divergence checks (bounds, non-finite values, MuJoCo
warnings) and the online metric sums of :class:`ftc.sim.metrics.MetricAccumulator`
(whose :meth:`~ftc.sim.metrics.MetricAccumulator.results` then gives the metrics).
Two drivers step MuJoCo around it (``stepper``), both :func:`_drive` (one compiled function):

* ``"window"`` (default): one compiled call per signal window runs each run through the
  window, calling ``mj_setState``, ``mj_step`` and ``mj_getState`` of
  ``libmujoco`` by address on the run's own C model and data
  (:class:`ftc.model.native.NativePlants`): the order of MuJoCo's ``rollout``, no Python
  per step;
* ``"batch"``: one compiled call per step for the whole batch around
  one ``mujoco.batch`` step on the plant's rows in place
  (:meth:`ftc.model.plant.BatchPlant.live`); the fallback, and ``FTC_STEPPER=batch``.

Both give the same bits.

What it supports is :func:`supported` (the rule :func:`ftc.sim.engine.engine_path`
applies): one input channel, the premise ``sin(x3)/x3`` on two vertices, the ``model``,
``ideal`` and ``filtered`` derivatives, actuator faults of every kind including stuck
windows, a voltage limit with or without the limit-aware law (its stuck detector and
events), a control period with zero-order hold and measurement and input delays with the
``rk4`` discretisation. Sensor faults, triggered faults and detection, the ``exact``
discretisation and ``p > 1`` run on the numpy loop.

Speed (``docs/speed.md``): the helpers are inlined into :func:`_drive`, the loop's arrays
are unpacked once per run and window and MuJoCo's state calls take a row index, not a
view (no reference counts per step: their atomic operations cost 7 % of a campaign's
time), and the design matrices of a batch are one table of its
distinct designs indexed per run (:func:`_designs`: a campaign batch of 128 runs over two
gains sets holds two rows), so the working set stays in the cache between MuJoCo steps.

Results: equal to the numpy loop's within round-off, not bit for bit: the kernel's
mat-vecs and blends sum in a fixed order without FMA, numpy's batched matmul goes through
BLAS kernels with their own order; the closed loop contracts, so the difference stays at
1e-16 of the states (``tests/test_kernel.py``, ``docs/speed.md``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from ftc import FTCError
from ftc.control.antiwindup import (
    HOLD,
    LIMIT_FRACTION,
    MIN_EXCITATION,
    RATIO,
    TAU_ENERGY,
    TAU_HP,
    TAU_VALUE,
)
from ftc.model.disturbance import disturbance_qfrc
from ftc.model.native import NativePlants
from ftc.model.native import available as native_available
from ftc.model.plant import LiveStep, fullphysics_from_x, step_cause
from ftc.model.timers import timers_off
from ftc.sim.compiled import Kernel, import_numba
from ftc.sim.loop_events import (
    AUTHORITY_GAP,
    MAX_AUTHORITY_EVENTS,
    authority_text,
    note_unlisted,
    stuck_text,
)
from ftc.sim.loop_io import CHUNK, BatchInputs, BatchOutput, SignalChunk
from ftc.sim.metrics import MetricAccumulator
from ftc.sim.sensor import output_states
from ftc.sim.stopping import ANGLE_BOUND, COMMAND_BOUND, NONFINITE_CAUSE, RATE_BOUND, bound_cause
from ftc.sim.trajectory import COLUMNS, MEASURED

#: Why a run stopped, by the code the kernel records (texts made by :func:`run_kernel`).
CODE_WARNED, CODE_NONFINITE, CODE_STATE, CODE_COMMAND = 1, 2, 3, 4
#: The derivative variants of the D term, by the code the kernel gets (index).
DERIVATIVES = ("model", "ideal", "filtered")
#: The limit-aware law's events, by the code the kernel records.
EVENT_AUTHORITY, EVENT_STUCK = 1, 2
#: The stuck detector's thresholds on squares, computed as ftc.control.antiwindup does.
RATIO2, MIN_EXCITATION2 = RATIO**2, MIN_EXCITATION**2


def _run(b, mj, fns, maddr, daddr, specs, timestep, maxval, before, k0, j0, j1, final, every,
         record, N, t_grid, t_prev, dt, inc_prev, inc_cur, a, scr):  # fmt: skip
    """Steps ``k0 + j0 .. k0 + j1 - 1`` of run ``b`` (steps ``j0 .. j1 - 1`` of the signal
    window starting at step ``k0``): the per-run body of the loop. Returns the number of
    MuJoCo warnings it saw (see below; then the caller looks at the flags or clears the
    counters).

    ``a`` holds the loop's arrays and constants (:func:`run_kernel` builds it; its names
    are unpacked below, once per call: a call covers a whole window of one run, so that
    the unpacking and its reference counts are not paid per step), ``scr`` the scratch
    arrays of :func:`_scratch`.

    The design matrices (``ICT2``, ``T2``, ``H``, ``sigma``, ``packed``, ``E_aw``) hold one
    row per distinct design of the batch, run b uses row ``gidx[b]`` (:func:`_designs`).
    ``phys`` holds the plant's rows: the time in column ``tcol``, x in ``xcols``, the
    voltage and the two generalised forces in ``ucols``; ``warn[b]`` is nonzero where MuJoCo
    warned on run b (a stepper's counters or flags, below).

    Each step: first the end of the previous step (unless it is step 0): the disturbance's
    position increment added to the plant state, the divergence checks at the previous
    step's end time (a stopped run is frozen at rest, its state and command kept in
    ``dead_x`` for the cause's text). Then, unless ``final`` (the end of the run's last
    step only: ``k0`` the number of steps, ``inc_prev`` and ``t_prev`` the last window's
    increments and last time), the step at time ``t_grid[j]``: the law at a control
    instant (every ``N`` steps, else its outputs held), the actuator (stuck windows
    included), the metrics (the trajectory row every ``every`` steps when ``record``), the
    software states over the period ``Ts`` and the plant's input. Then, with ``mj``,
    MuJoCo steps the run: ``mj_setState`` of the row's state and inputs, ``mj_step`` and
    ``mj_getState`` on the run's own C model and data (:class:`ftc.model.native.NativePlants`;
    the addresses ``fns``, ``maddr``, ``daddr``). A C ``mjData``'s warning counters are not
    in its state, so the steps on which MuJoCo warns are told by what its warnings do to
    this plant: a step that does not end at its start time plus the model's time step was
    reset (a bad position, velocity or acceleration), and a control that is not finite or
    beyond ``maxval`` (``mujoco.mjMAXVAL``, MuJoCo's own bound) raised ``mjWARN_BADCTRL``.
    Then the run's flag ``warn[b, 0]`` is set (its next step stops it, as a warning counter
    does) and its row before the step kept in ``before[b]``:
    :func:`ftc.model.plant.step_cause` replays that step for the warning's own text.
    Without ``mj`` the caller steps MuJoCo (``mujoco.batch``) between calls of one step.
    """
    (
        phys, tcol, xcols, ucols, warn, u_w, d0_w, qfrc_w, noise_w, gain_w, add_w, stuck_w,
        sv_w, limit, C, ICT2, T2, H, sigma, packed, gidx, on, lo, hi, fmD, fmb, bound,
        y_of, w, xI, gphi, alive, dead_at, cause, dead_x, u_f_prev, u_act_prev, held,
        was_stuck, ws, first_end, last_start, count, win_sq, win_max, run_sq, run_max,
        total, out_steps, first_sq, last_sq, u_f_max, fhat_max, internal_max, rows, any_aw,
        aw, E_aw, frozen, s_hold, last_exceed, n_exceed, det, detected, det_at, det_sv,
        ev_n, ev_t, ev_code, ev_val, sat_time, exceed_time, exceed_at, any_special, deriv,
        tau, w_filt, eyr_prev, d_w, Rm, Ts, hold, hxr, hxhat, d_y, d_u, ybuf, ubuf
    ) = a  # fmt: skip
    (x, y, y_now, xhat, ey, eyr, fl, kin, Mf, cin, c, k1, k2, k3, k4, tmp, GPhiC, e, internal,
     wv, row) = scr  # fmt: skip
    m, n = C.shape
    p = 1
    nI = xI.shape[1]
    nw = 2 * n + p
    # offsets of the packed blocks M (2n, 2n), Cin (2n, nc), K (p, nK), GPhi (p, m), Bm (n, p)
    nc = 1 + p + m + p
    oM = 0
    oC = oM + 4 * n * n
    oK = oC + 2 * n * nc
    nK = m + nI + p + m
    oG = oK + p * nK
    oB = oG + p * m
    g = gidx[b]  # the run's design: its rows of the design matrices
    nwarn = 0
    for jj in range(j0, j1):
        j = -1 if final else jj
        k = k0 + jj
        first = k == 0
        live_t = k > 0
        control = k % N == 0 and not final
        rec_row = k // every if record and k % every == 0 and not final else -1
        inc_w = inc_cur if j > 0 else inc_prev  # the disturbance's position increments
        fin_j = j - 1 if j > 0 else inc_prev.shape[1] - 1
        t_fin = (t_grid[j - 1] if j > 0 else t_prev) + dt
        t = t_fin if final else t_grid[j]
        warned = 0
        head_y = k % ybuf.shape[1]  # the delay lines' heads: one slot per step, 0 at k = 0
        head_u = k % ubuf.shape[1]
        if not first:
            for i in range(2):
                phys[b, xcols[2 * i]] += inc_w[b, fin_j, i]
            if alive[b]:
                code = 0
                for i in range(warn.shape[1]):
                    if warn[b, i] != 0:
                        code = 1
                if code == 1:
                    warned = 1
                s_w = 0.0  # the sums of the numpy loop's check, in numba's order (array.sum)
                for i in range(w.shape[1]):
                    s_w += w[b, i]
                s_i = 0.0
                for i in range(nI):
                    s_i += xI[b, i]
                s_f = 0.0
                for i in range(w_filt.shape[1]):
                    s_f += w_filt[b, i]
                s = u_act_prev[b] + s_w + s_i + s_f
                if not math.isfinite(s) and code == 0:
                    code = 2
                if code == 0:
                    for i in range(n):
                        v = phys[b, xcols[i]]
                        if not (abs(v) <= bound[i]):
                            code = 3
                if code == 0 and not (abs(u_f_prev[b]) <= COMMAND_BOUND):
                    code = 4
                if code != 0:
                    for i in range(n):
                        dead_x[b, i] = phys[b, xcols[i]]
                    alive[b] = False
                    dead_at[b] = t_fin
                    cause[b] = code
                    phys[b, tcol] = 0.0
                    for i in range(n):
                        phys[b, xcols[i]] = 0.0
                    w[b, :] = 0.0
                    xI[b, :] = 0.0
                    w_filt[b, :] = 0.0
        nwarn += warned
        if final:  # the end of the last step only
            continue
        live = 1.0 if alive[b] else 0.0
        for i in range(n):
            x[i] = phys[b, xcols[i]]
        for r in range(m):
            acc = 0.0
            for i in range(n):
                acc += x[i] * C[r, i]
            y_now[r] = acc + noise_w[b, j, r]
        if d_y > 0:  # the controller reads the measurement taken d_y steps earlier
            if first:  # before the first one arrives: the measurement at t = 0
                for q in range(ybuf.shape[1]):
                    for r in range(m):
                        ybuf[b, q, r] = y_now[r]
            for r in range(m):
                y[r] = ybuf[b, head_y, r]
                ybuf[b, head_y, r] = y_now[r]
        else:
            for r in range(m):
                y[r] = y_now[r]
        if control:  # a control instant t_k: the law runs
            theta_l = y[2]
            r_pi = theta_l / np.pi
            yy = np.pi * (r_pi if r_pi != 0.0 else 1.0e-20)
            xi = math.sin(yy) / yy
            xc = min(max(xi, lo), hi)
            mu0 = (xc - lo) / (hi - lo)
            mu1 = 1.0 - mu0
            for q in range(fl.shape[0]):
                fl[q] = 0.0 + mu0 * packed[g, 0, q] + mu1 * packed[g, 1, q]
            # observer output, e_y, fault estimate
            for r in range(n):
                acc = 0.0
                for i in range(m):
                    acc += T2[g, r, i] * y[i]
                xhat[r] = w[b, n + r] + acc
            for r in range(m):
                acc = 0.0
                for i in range(n):
                    acc += xhat[i] * C[r, i]
                ey[r] = y[r] - acc
            fhat = w[b, 2 * n]
            if live_t:  # a previous step: the exact sum of (7)
                acc = 0.0
                for i in range(m):
                    acc += gphi[b, i] * ey[i]
                fhat = fhat + acc
            else:
                fhat = fhat + 0.0
            if frozen[b]:  # a stuck actuator detected: the fault estimate frozen at 0
                fhat = 0.0
            for r in range(m):
                acc = 0.0
                for i in range(n):
                    acc += w[b, i] * C[r, i]
                eyr[r] = acc - y[r]
            u = u_w[b, j]
            # law (8), engine.run_numpy's variants: model, rhs = C (x_r' - A xhat - B (fhat +
            # u)), gain = C B; ideal, rhs = C (x_r' - A x - B (a u + b) - R d), gain = a C B;
            # filtered, rhs = the filtered difference of e_yr, gain = 0
            dv = deriv[b]
            ga = gain_w[b, j]
            for r in range(n):
                ax = 0.0
                axh = 0.0
                for i in range(n):
                    ax += fl[oM + r * 2 * n + i] * w[b, i]
                    axh += fl[oM + r * 2 * n + i] * xhat[i]
                bm = fl[oB + r]
                if dv == 1:
                    axx = 0.0
                    for i in range(n):
                        axx += fl[oM + r * 2 * n + i] * x[i]
                    dd = 0.0
                    for q in range(Rm.shape[1]):
                        dd += d_w[b, j, q] * Rm[r, q]
                    tmp[r] = (((ax + bm * u) - axx) - bm * (ga * u + add_w[b, j])) - dd
                else:
                    tmp[r] = ((ax + bm * u) - axh) - bm * (fhat + u)
            if any_special:
                if live_t:
                    for i in range(m):
                        w_filt[b, i] = (tau[b] * w_filt[b, i] + (eyr[i] - eyr_prev[b, i])) / (
                            tau[b] + Ts)
                for i in range(m):
                    eyr_prev[b, i] = eyr[i]
            kd = 0.0
            for i in range(m):
                cb = 0.0
                for r in range(n):
                    cb += C[i, r] * fl[oB + r]
                if dv == 1:
                    cb = cb * ga
                elif dv == 2:
                    cb = 0.0
                kd += fl[oK + m + nI + p + i] * cb
            den = 1.0 + kd
            for i in range(m):
                kin[i] = eyr[i]
            for i in range(nI):
                kin[m + i] = xI[b, i]
            kin[m + nI] = fhat
            for i in range(m):
                acc = 0.0
                for r in range(n):
                    acc += tmp[r] * C[i, r]
                kin[m + nI + p + i] = w_filt[b, i] if dv == 2 else acc
            acc = 0.0
            for i in range(nK):
                acc += fl[oK + i] * kin[i]
            v = acc / den
            u_f = u + on[b] * v
            u_c = u_f
            exceeded = False
            saturated = False
            if any_aw:  # the limit-aware law (ftc.control.antiwindup), engine.run_numpy's order
                lim = limit[b]
                if aw[b]:
                    u_c = min(max(u_f, -lim), lim)
                if frozen[b]:
                    u_c = s_hold[b]
                need = u + fl[oK + m + nI] * fhat
                exceeded = aw[b] and alive[b] and abs(need) > lim
                saturated = aw[b] and alive[b] and abs(u_f) > lim
                if exceeded and t - last_exceed[b] > AUTHORITY_GAP:
                    n_exceed[b] += 1
                    if n_exceed[b] <= MAX_AUTHORITY_EVENTS:
                        _event(b, t, EVENT_AUTHORITY, abs(need), ev_n, ev_t, ev_code, ev_val)
                if exceeded:
                    last_exceed[b] = t
                # StuckDetector.update(t, u, u_c + fhat, alive) at the period dt
                u_est = u_c + fhat
                if k == 0:  # the first control instant: the filters start
                    det[b, 0] = u
                    det[b, 1] = u_est
                    det[b, 4] = u_est
                det[b, 0] += (Ts / TAU_HP) * (u - det[b, 0])
                det[b, 1] += (Ts / TAU_HP) * (u_est - det[b, 1])
                det[b, 4] += (Ts / TAU_VALUE) * (u_est - det[b, 4])
                hu = u - det[b, 0]
                ha = u_est - det[b, 1]
                det[b, 2] += (Ts / TAU_ENERGY) * (hu * hu - det[b, 2])
                det[b, 3] += (Ts / TAU_ENERGY) * (ha * ha - det[b, 3])
                cond = (det[b, 3] < RATIO2 * det[b, 2]) and (det[b, 2] > MIN_EXCITATION2) and (
                    abs(det[b, 4]) < LIMIT_FRACTION * lim)
                det[b, 5] = det[b, 5] + 1.0 if cond else 0.0
                if det[b, 5] * Ts >= HOLD and aw[b] and alive[b] and not detected[b]:
                    detected[b] = True
                    det_at[b] = t
                    det_sv[b] = det[b, 4]
                    _event(b, t, EVENT_STUCK, det[b, 4], ev_n, ev_t, ev_code, ev_val)
                    frozen[b] = True  # from here on (the software step below included)
                    s_hold[b] = det[b, 4]
            for i in range(n):
                hxr[b, i] = w[b, i]
                hxhat[b, i] = xhat[i]
            hold[b, 0] = u
            hold[b, 1] = u_f
            hold[b, 2] = u_c
            hold[b, 3] = fhat
            hold[b, 4] = theta_l
            hold[b, 5] = xi
            hold[b, 6] = mu0
            hold[b, 7] = mu1
            hold[b, 8] = 1.0 if exceeded else 0.0
            hold[b, 9] = 1.0 if saturated else 0.0
        # between control instants the law's outputs are held (zero-order hold)
        u = hold[b, 0]
        u_f = hold[b, 1]
        u_c = hold[b, 2]
        fhat = hold[b, 3]
        theta_l = hold[b, 4]
        xi = hold[b, 5]
        mu0 = hold[b, 6]
        mu1 = hold[b, 7]
        exceeded = hold[b, 8] != 0.0
        saturated = hold[b, 9] != 0.0
        for i in range(n):
            xhat[i] = hxhat[b, i]
        # the command the actuator receives, d_u steps late (0 V before the first)
        if d_u > 0:
            u_cmd = ubuf[b, head_u, 0]
            u_in = ubuf[b, head_u, 1]
            ubuf[b, head_u, 0] = u_c
            ubuf[b, head_u, 1] = u
        else:
            u_cmd = u_c
            u_in = u
        st = stuck_w[b, j]
        if st and not was_stuck[b]:  # onset: the given value, or the command held
            held[b] = u_cmd if math.isnan(sv_w[b, j]) else sv_w[b, j]
        was_stuck[b] = st
        ua = gain_w[b, j] * (u_cmd if alive[b] else 0.0) + add_w[b, j]
        if st:
            ua = held[b]
        u_act = min(max(ua, -limit[b]), limit[b])
        if rec_row >= 0:
            _record(rows[b, rec_row], t, x, hxr[b], xhat, u, u_f, u_act, u_cmd, u_c, fhat,
                    d0_w[b, j], xi, mu0, mu1, theta_l, y_now, y_of)  # fmt: skip
        # metrics (MetricAccumulator.add / add_limits)
        win = live * (1.0 if t >= ws[b] else 0.0)
        f = u_act - u_cmd
        feq = 0.0
        for i in range(n):
            feq += fmD[b, i] * x[i]
        feq = feq + fmb[b] * u_act - u_cmd
        for r in range(m):
            acc = 0.0
            for i in range(n):
                acc += (hxr[b, i] - x[i]) * C[r, i]
            e[r] = acc
        e[m] = f - fhat
        for i in range(n):
            e[m + 1 + i] = x[i] - xhat[i]
        e[m + 1 + n] = feq - fhat
        count[b] += win
        for i in range(e.shape[0]):
            e[i] *= win
            win_sq[b, i] += e[i] * e[i]
            win_max[b, i] = max(win_max[b, i], abs(e[i]))
        total[b] += live
        rr0 = u_act * live
        rr1 = (u_cmd - u_in) * live
        rr2 = f * live
        rr3 = feq * live
        run_sq[b, 0] += rr0 * rr0
        run_sq[b, 1] += rr1 * rr1
        run_sq[b, 2] += rr2 * rr2
        run_sq[b, 3] += rr3 * rr3
        run_max[b, 0] = max(run_max[b, 0], abs(rr0))
        run_max[b, 1] = max(run_max[b, 1], abs(rr1))
        run_max[b, 2] = max(run_max[b, 2], abs(rr2))
        run_max[b, 3] = max(run_max[b, 3], abs(rr3))
        out_steps[b] += live * (1.0 if abs(theta_l) > np.pi / 2 else 0.0)
        fe = 1.0 if t < first_end[b] else 0.0
        la = 1.0 if t >= last_start[b] else 0.0
        for r in range(m):
            sq = e[r] ** 2
            first_sq[b, r] += fe * sq
            last_sq[b, r] += la * sq
        u_f_max[b] = max(u_f_max[b], live * abs(u_f))
        sat_time[b] += dt * (1.0 if saturated else 0.0)
        exceed_time[b] += dt * (1.0 if exceeded else 0.0)
        if exceeded and math.isnan(exceed_at[b]):
            exceed_at[b] = t
        fhat_max[b] = max(fhat_max[b], live * abs(fhat))
        # the plant's input
        phys[b, ucols[0]] = u_act if alive[b] else 0.0
        phys[b, ucols[1]] = qfrc_w[b, j, 0]
        phys[b, ucols[2]] = qfrc_w[b, j, 1]
        if control:  # the software states only change at the control instants
            for i in range(nw):
                internal[i] = abs(w[b, i])
            for i in range(nI):
                internal[nw + i] = abs(xI[b, i])
            for i in range(m):
                internal[nw + nI + i] = abs(w_filt[b, i])
            internal[nw + nI + m] = abs(fhat)
            for i in range(n):
                internal[nw + nI + m + 1 + i] = abs(xhat[i])
            for i in range(internal.shape[0]):
                internal_max[b, i] = max(internal_max[b, i], internal[i] if alive[b] else 0.0)
            # [x_r; z; q] over the step: Mfull, c, RK4 (engine.run_batch, step 5)
            keep = 0.0 if frozen[b] else 1.0
            sg = sigma[g] * keep
            for r in range(m):
                acc = 0.0
                for i in range(m):
                    acc += ICT2[g, r, i] * y[i]
                tmp[r] = acc
            eyy = 0.0
            for i in range(m):
                eyy += fl[oG + i] * tmp[i]
            eyy = eyy * keep
            for i in range(n):
                acc = 0.0
                for r in range(m):
                    acc += fl[oG + r] * C[r, i]
                GPhiC[i] = acc
            for r in range(2 * n):
                for i in range(2 * n):
                    Mf[r, i] = fl[oM + r * 2 * n + i]
            for r in range(n):
                Fr = fl[oC + (n + r) * nc + nc - 1] * keep
                for i in range(n):
                    Mf[n + r, n + i] -= Fr * GPhiC[i]
                Mf[n + r, 2 * n] = Fr
            for i in range(n):
                Mf[2 * n, n + i] = -sg * GPhiC[i]
            cin[0] = u
            cin[1] = u_c
            for i in range(m):
                cin[2 + i] = y[i]
            cin[2 + m] = eyy
            for r in range(2 * n):
                acc = 0.0
                for i in range(nc):
                    acc += fl[oC + r * nc + i] * cin[i]
                c[r] = acc
            c[2 * n] = sg * eyy
            acc = 0.0
            for i in range(m):
                acc += fl[oG + i] * ey[i]
            w[b, 2 * n] = fhat - acc
            for i in range(nw):
                wv[i] = w[b, i]
            _rk4(Mf, c, wv, Ts, k1, k2, k3, k4, tmp)
            for i in range(nw):
                w[b, i] = wv[i]
            if not frozen[b]:  # integral_step, back-calculation where the law is limit-aware
                for i in range(nI):
                    acc = 0.0
                    for r in range(m):
                        acc += H[g, i, r] * eyr[r]
                    xi_new = xI[b, i] + Ts * acc
                    if any_aw:
                        xi_new = xi_new + (Ts if aw[b] else 0.0) * (E_aw[g, i] * (u_c - u_f))
                    xI[b, i] = xi_new
            for i in range(m):
                gphi[b, i] = fl[oG + i]
        u_f_prev[b] = u_f
        u_act_prev[b] = u_act
        if mj:  # MuJoCo's step of the run's own C model and data
            for i in range(8):
                row[i] = phys[b, i]
            _call_state(fns[1], maddr[b], daddr[b], phys, b, specs[1])
            _call_step(fns[0], maddr[b], daddr[b])
            _call_state(fns[2], maddr[b], daddr[b], phys, b, specs[0])
            reset = phys[b, 0] != row[0] + timestep[b]
            if (reset or not (abs(row[5]) <= maxval)) and warn[b, 0] == 0:
                warn[b, 0] = 1
                nwarn += 1
                for i in range(8):
                    before[b, i] = row[i]
    return nwarn


def _drive(mj, fns, maddr, daddr, specs, timestep, maxval, before, k0, j0, j1, final, every,
           record, N, t_grid, t_prev, dt, inc_prev, inc_cur, a, scr):  # fmt: skip
    """:func:`_run` for every run of the batch, run after run (compiled by numba; the
    rows ``a[0]`` are (B, 8): time, qpos, qvel, ctrl, qfrc_applied). The two steppers of
    :func:`run_kernel`: ``"window"`` calls it once per signal window with ``mj`` (MuJoCo
    stepped here, the order of MuJoCo's ``rollout``: one run's model, data and loop state
    stay in the cache through the window), ``"batch"`` once per step without, around one
    ``mujoco.batch`` step of the batch (:class:`ftc.model.plant.LiveStep`). Returns the
    number of MuJoCo warnings seen."""
    nwarn = 0
    for b in range(a[0].shape[0]):
        nwarn += _run(b, mj, fns, maddr, daddr, specs, timestep, maxval, before, k0, j0, j1,
                      final, every, record, N, t_grid, t_prev, dt, inc_prev, inc_cur, a,
                      scr)  # fmt: skip
    return nwarn


#: numba intrinsics calling a C function by address (:func:`_intrinsics`), set by
#: :func:`compiled` before :func:`_drive` is compiled.
_call_step: Any = None
_call_state: Any = None


def _intrinsics(numba: Any) -> tuple[Any, Any]:
    """numba intrinsics calling a C function by address: ``f(m, d)`` (``mj_step``) and
    ``f(m, d, &arr[row, 0], int spec)`` (``mj_setState``, ``mj_getState`` on a row of a
    C-contiguous 2-d array: no view, so no reference count, per call). The
    addresses are arguments, not constants, so the compiled code can be cached."""
    from llvmlite import ir

    types = numba.types
    vp = ir.IntType(8).as_pointer()

    @numba.extending.intrinsic
    def call_step(typingctx: Any, f: Any, m: Any, d: Any) -> Any:
        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            fty = ir.FunctionType(ir.VoidType(), [vp, vp])
            fp = builder.inttoptr(args[0], fty.as_pointer())
            builder.call(fp, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp)])
            return context.get_dummy_value()

        return types.void(types.int64, types.int64, types.int64), codegen

    @numba.extending.intrinsic
    def call_state(typingctx: Any, f: Any, m: Any, d: Any, arr: Any, row: Any, spec: Any) -> Any:
        def codegen(context: Any, builder: Any, signature: Any, args: Any) -> Any:
            from numba.core import cgutils

            dp = ir.DoubleType().as_pointer()
            fty = ir.FunctionType(ir.VoidType(), [vp, vp, dp, ir.IntType(32)])
            fp = builder.inttoptr(args[0], fty.as_pointer())
            aty = signature.args[3]
            ary = context.make_array(aty)(context, builder, args[3])
            zero = context.get_constant(types.intp, 0)
            ptr = cgutils.get_item_pointer(context, builder, aty, ary, [args[4], zero])
            spec32 = builder.trunc(args[5], ir.IntType(32))
            builder.call(fp, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp),
                              builder.bitcast(ptr, dp), spec32])  # fmt: skip
            return context.get_dummy_value()

        sig = types.void(types.int64, types.int64, types.int64, arr, types.int64, types.int64)
        return sig, codegen

    return call_step, call_state


def _event(b, t, code, value, ev_n, ev_t, ev_code, ev_val):
    """Append event ``code`` with ``value`` at ``t`` to run b's bounded buffer."""
    k = ev_n[b]
    if k < ev_t.shape[1]:
        ev_t[b, k] = t
        ev_code[b, k] = code
        ev_val[b, k] = value
        ev_n[b] = k + 1


def _mv(M, x, out):
    """out = M x with the sum over columns in order (no FMA)."""
    for r in range(M.shape[0]):
        acc = 0.0
        for i in range(M.shape[1]):
            acc += M[r, i] * x[i]
        out[r] = acc


def _rk4(M, c, x, dt, k1, k2, k3, k4, tmp):
    """One RK4 step of x' = M x + c in place, in :func:`ftc.control.laws.rk4_affine`'s
    order of operations."""
    nw = x.shape[0]
    _mv(M, x, k1)
    for i in range(nw):
        k1[i] += c[i]
        tmp[i] = x[i] + 0.5 * dt * k1[i]
    _mv(M, tmp, k2)
    for i in range(nw):
        k2[i] += c[i]
        tmp[i] = x[i] + 0.5 * dt * k2[i]
    _mv(M, tmp, k3)
    for i in range(nw):
        k3[i] += c[i]
        tmp[i] = x[i] + dt * k3[i]
    _mv(M, tmp, k4)
    for i in range(nw):
        k4[i] += c[i]
        x[i] = x[i] + (dt / 6.0) * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])


def _record(row, t, x, wb, xhat, u, u_f, u_act, u_cmd, u_c, fhat, d0, xi, mu0, mu1, theta_l, y,
            y_of):  # fmt: skip
    """One trajectory row in the order of :data:`ftc.sim.trajectory.COLUMNS` and then
    :data:`ftc.sim.trajectory.MEASURED` (the measurement of the states in ``y_of``, the
    others left NaN)."""
    n = x.shape[0]
    row[0] = t
    for i in range(n):
        row[1 + i] = x[i]
        row[1 + n + i] = wb[i]
        row[1 + 2 * n + i] = xhat[i]
    o = 1 + 3 * n
    row[o] = u
    row[o + 1] = u_f
    row[o + 2] = u_act
    row[o + 3] = u_act - u_cmd
    row[o + 4] = fhat
    row[o + 5] = d0
    row[o + 6] = xi
    row[o + 7] = mu0
    row[o + 8] = mu1
    row[o + 9] = 1.0 if abs(theta_l) <= np.pi / 2 else 0.0
    row[o + 10] = u_c
    for r in range(y.shape[0]):
        row[o + 11 + y_of[r]] = y[r]




_COMPILED: dict[str, Any] = {}


def available() -> bool:
    """True when numba can be imported (the kernel needs it; imported once per process,
    through :func:`ftc.sim.compiled.import_numba`, which sets its cache directory)."""
    if "numba" in _COMPILED:
        return bool(_COMPILED["numba"])
    try:
        import_numba()
        _COMPILED["numba"] = True
    except (ImportError, OSError):  # not installed, or llvmlite's library not loadable
        _COMPILED["numba"] = False
    return bool(_COMPILED["numba"])


def _helpers() -> None:
    """Make the kernel's helpers numba dispatchers, inlined into their callers (once)."""
    if "helpers" not in _COMPILED:
        g = globals()
        for name in ("_mv", "_rk4", "_record", "_event", "_run"):
            g[name] = Kernel(g[name], inline=True).dispatcher()
        _COMPILED["helpers"] = True


def compiled() -> Callable[..., int]:
    """The numba-compiled :func:`_drive` (its helpers inlined, MuJoCo called by address),
    compiled or loaded from the cache of :mod:`ftc.sim.compiled` on the first call of a
    process."""
    if "drive" not in _COMPILED:
        _helpers()
        g = globals()
        g["_call_step"], g["_call_state"] = _intrinsics(import_numba())
        g["_drive"] = Kernel(g["_drive"]).dispatcher()
        _COMPILED["drive"] = g["_drive"]
    return _COMPILED["drive"]


#: MuJoCo's bound on a control (``mj_isBad``): beyond it, or not finite, it warns.
MAXVAL = float(mujoco.mjMAXVAL)
#: The ways :func:`run_kernel` steps MuJoCo (its ``stepper``).
STEPPERS = ("window", "batch")
#: The environment variable that forces one of :data:`STEPPERS`.
STEPPER_ENV = "FTC_STEPPER"


def default_stepper() -> str:
    """``$FTC_STEPPER`` when set, else ``"window"`` (``"batch"`` where ``libmujoco``
    cannot be called: :func:`ftc.model.native.available`)."""
    return os.environ.get(STEPPER_ENV) or "window"


def _scratch(m: int, n: int, nI: int, q: int, ne: int, ni: int) -> tuple[np.ndarray, ...]:
    """The scratch arrays of :func:`_run`, in the order it unpacks them (reused by every
    run and step: each is written before it is read; ``Mf``'s entries outside the ones
    :func:`_run` writes stay 0)."""
    p = 1
    nw = 2 * n + p
    return (np.empty(n), np.empty(m), np.empty(m), np.empty(n), np.empty(m), np.empty(m),
            np.empty(q), np.empty(m + nI + p + m), np.zeros((nw, nw)), np.empty(1 + p + m + p),
            np.empty(nw), np.empty(nw), np.empty(nw), np.empty(nw), np.empty(nw), np.empty(nw),
            np.empty(n), np.empty(ne), np.empty(ni), np.empty(nw), np.empty(8))  # fmt: skip


def supported(inp: BatchInputs) -> str:
    """Why the kernel cannot run batch ``inp`` (:class:`ftc.sim.engine.BatchInputs`), or
    ``""`` when it can (see the module docstring)."""
    mats = inp.mats
    p = mats.B_all.shape[-1]
    tm = inp.timing
    if p != 1:
        return f"one input channel, not p = {p}"
    if not np.isin(inp.derivative, DERIVATIVES).all():
        return f"the derivatives {', '.join(DERIVATIVES)} only"
    why = supports(inp.sensing is not None, tm.discretisation)
    if why:
        return why
    if mats.model.premise.index != 2 or mats.model.premise.name != "sin(x3)/x3":
        return "the premise sin(x3)/x3 only"
    if mats.packed.shape[1] != 2:
        return "two vertices only"
    return ""


def supports(sensing: bool, discretisation: str) -> str:
    """The part of :func:`supported` a scenario file decides: why the kernel cannot run a
    batch with the engine's sensing hooks or not (``sensing``: sensor faults, triggered
    faults or detection) and with that ``discretisation``, or ``""`` when it can (the run
    size estimate's choice of cost, :func:`ftc.sim.runsize.run_time`)."""
    if sensing:
        return "no sensor faults, triggered faults or detection"
    if discretisation != "rk4":
        return "the rk4 discretisation of the software states only"
    return ""


@timers_off()
def run_kernel(
    inp: BatchInputs,
    record: bool = False,
    record_every: int = 1,
    progress: Callable[[int, int], None] | None = None,
    stepper: str | None = None,
) -> BatchOutput:
    """:func:`ftc.sim.engine.run_batch` on the compiled kernel.

    ``stepper`` (default :func:`default_stepper`): ``"window"``, one compiled call per
    signal window stepping MuJoCo itself run after run; ``"batch"``, one compiled call
    per step around one ``mujoco.batch`` step of the batch (both :func:`_drive`). The
    same bits either way (``tests/test_kernel.py``). MuJoCo's profiler timers are off
    while it runs (:func:`ftc.model.timers.timers_off`).

    Same arguments and result (:class:`ftc.sim.engine.BatchOutput`). Raises FTCError for
    a batch outside :func:`supported`. ``events`` hold the limit-aware law's texts
    (:mod:`ftc.sim.loop_events`), as the numpy loop's; a stopped run's cause is the text
    of :func:`ftc.sim.stopping.divergence_cause` (MuJoCo's own warning text for a warned
    run).
    """
    why = supported(inp)
    if why:
        raise FTCError(f"the compiled engine cannot run this batch: it supports {why}")
    mats, dt = inp.mats, inp.dt
    how = stepper if stepper is not None else default_stepper()
    if how not in STEPPERS:
        raise FTCError(f"{STEPPER_ENV}={how!r}: expected one of {', '.join(STEPPERS)}")
    use_window = how == "window" and native_available()
    src = inp.source()
    B, T = inp.Jm.shape[0], src.steps
    C = np.ascontiguousarray(mats.C, dtype=float)
    m, n = C.shape
    p = 1
    ICT2 = np.ascontiguousarray(np.eye(m) - C @ mats.T2, dtype=float)  # (B, m, m)
    mats.check_assumption4()
    x0 = np.ascontiguousarray(np.broadcast_to(inp.x0, (B, n)), dtype=float)
    native: NativePlants | None = None
    if use_window:
        try:  # a plant whose rows are not (time, qpos, qvel | ctrl, qfrc) steps by batch
            native = NativePlants(inp.plant.models)
        except RuntimeError:
            native = None
    kern = compiled()
    # the window stepper's MuJoCo: function and struct addresses, state specs, time steps
    mjargs = (native.fns, native.maddr, native.daddr, native.specs, native.timestep, MAXVAL) \
        if native is not None else (np.zeros(3, np.int64), np.zeros(B, np.int64),
                                    np.zeros(B, np.int64), np.zeros(2, np.int64), np.zeros(B),
                                    MAXVAL)  # fmt: skip
    live: LiveStep | None = None
    before = np.zeros((B, 8))  # a flagged run's row before its step (the window stepper)
    if native is not None:
        rows0 = np.zeros((B, 8))
        rows0[:, :5] = fullphysics_from_x(x0)
        cols = np.arange(8)
        # laid out as the Batch's counters (int32, strided): the same compiled types
        warn = np.zeros((B, 1, 2), dtype=np.int32)[:, :, 1]
    else:
        live = inp.plant.live(fullphysics_from_x(x0))
        rows0, cols, warn = live.rows, live.cols, live.warn
    T2 = np.ascontiguousarray(mats.T2, dtype=float)
    w = np.concatenate([x0, x0 - (T2 @ (x0 @ C.T)[..., None])[..., 0], np.zeros((B, p))],
                       axis=1)  # fmt: skip
    nI = mats.H.shape[1]
    xI = np.zeros((B, nI))
    gphi = np.zeros((B, m))
    alive = np.ones(B, dtype=np.bool_)
    dead_at = np.full(B, np.nan)
    cause = np.zeros(B, dtype=np.int64)
    dead_x = np.zeros((B, n))
    u_f_prev, u_act_prev, held = np.zeros(B), np.zeros(B), np.zeros(B)
    was_stuck = np.zeros(B, dtype=np.bool_)
    on = inp.controller_on.astype(float)
    R = inp.R
    R_pos = dt * R[[0, 2]]
    J = np.stack([inp.Jm, inp.Jl], axis=-1)[:, None, :]
    bound = np.array([ANGLE_BOUND, RATE_BOUND, ANGLE_BOUND, RATE_BOUND])
    lo, hi = float(mats.model.lo), float(mats.model.hi)
    acc = MetricAccumulator(B, C, inp.window_start, dt, T * dt, inp.fault_map)
    fmD, fmb = (np.zeros((B, n)), np.ones(B)) if inp.fault_map is None else inp.fault_map
    fmD, fmb = np.ascontiguousarray(fmD, dtype=float), np.ascontiguousarray(fmb, dtype=float)
    internal_max = np.zeros((B, 3 * n + 2 * p + nI + m))
    every = max(1, int(record_every))
    width = len(COLUMNS) + len(MEASURED)
    rows = np.full((B, -(-T // every) if record else 0, width), np.nan)
    c = np.ascontiguousarray
    E_all = np.zeros((B, nI)) if mats.E_aw is None else mats.E_aw[:, :, 0]
    gidx, (ICT2, T2, H, sigma, packed, E_aw) = _designs(
        ICT2, T2, mats.H, np.broadcast_to(mats.sigma, (B,)), mats.packed, E_all)
    consts = (C, ICT2, T2, H, sigma, packed, gidx, on, lo, hi, fmD, fmb, bound,
              output_states(C).astype(np.int64))  # fmt: skip
    state = (w, xI, gphi, alive, dead_at, cause, dead_x, u_f_prev, u_act_prev, held, was_stuck)
    metric = (acc.ws, acc.first_end, acc.last_start, acc.count, acc.win_sq, acc.win_max,
              acc.run_sq, acc.run_max, acc.total, acc.out_steps, acc.first_sq, acc.last_sq,
              acc.u_f_max, acc.fhat_max, internal_max, rows)  # fmt: skip
    mj = (rows0, int(cols[0]), c(cols[[1, 3, 2, 4]]), c(cols[5:8]), warn)
    aw = np.zeros(B, dtype=np.bool_) if inp.anti_windup is None else inp.anti_windup.astype(bool)
    aw &= inp.controller_on.astype(bool)
    cap = MAX_AUTHORITY_EVENTS + 1  # at most that many authority events and one stuck
    det_at, det_sv = np.full(B, np.nan), np.full(B, np.nan)
    n_exceed, ev_n = np.zeros(B, dtype=np.int64), np.zeros(B, dtype=np.int64)
    ev_t, ev_val, ev_code = np.zeros((B, cap)), np.zeros((B, cap)), np.zeros((B, cap), np.int64)
    limits = (bool(aw.any()), aw, E_aw, np.zeros(B, dtype=np.bool_), np.zeros(B),
              np.full(B, -np.inf), n_exceed, np.zeros((B, 6)), np.zeros(B, dtype=np.bool_),
              det_at, det_sv, ev_n, ev_t, ev_code, ev_val,
              acc.sat_time, acc.exceed_time, acc.exceed_at)  # fmt: skip
    deriv = np.array([DERIVATIVES.index(str(v)) for v in inp.derivative], dtype=np.int64)
    w_filt = np.zeros((B, m))
    special = (bool((deriv > 0).any()), deriv, c(np.broadcast_to(inp.tau, (B,)), dtype=float),
               w_filt, np.zeros((B, m)))  # fmt: skip
    Rm = c(R, dtype=float)
    tm = inp.timing
    N, d_y, d_u = int(tm.period_steps), int(tm.measurement_steps), int(tm.input_steps)
    timing = (N * dt, np.zeros((B, 10)), np.zeros((B, n)), np.zeros((B, n)), d_y, d_u,
              np.zeros((B, max(d_y, 1), m)), np.zeros((B, max(d_u, 1), 2)))  # fmt: skip
    scr = _scratch(m, n, nI, packed.shape[2], acc.win_sq.shape[1], internal_max.shape[1])
    k1 = 0
    win: tuple[np.ndarray, ...] = ()
    inc_prev = np.zeros((B, 1, 2))
    t_prev = 0.0
    causes_mj: dict[int, str] = {}
    a: tuple[Any, ...] = ()
    err_state = np.seterr(over="ignore", invalid="ignore")
    try:
        for k0 in range(0, T, CHUNK):
            k1 = min(k0 + CHUNK, T)
            if progress is not None:
                progress(k0, int(alive.sum()))
            if win:
                inc_prev = win[3]
            win = _window_signals(src.chunk(k0, k1), R, J, R_pos, m)
            t_grid = np.arange(k0, k1) * dt
            a = (*mj, *win[:3], *win[4:-1], *consts, *state, *metric, *limits, *special,
                 win[-1], Rm, *timing)  # fmt: skip
            if native is not None:
                if kern(True, *mjargs, before, k0, 0, k1 - k0, False, every, record, N, t_grid,
                        t_prev, dt, inc_prev, win[3], a, scr):  # fmt: skip
                    for hit in np.flatnonzero(warn[:, 0] != 0).tolist():
                        if hit not in causes_mj:
                            causes_mj[hit] = step_cause(native.models[hit], before[hit])
            else:
                assert live is not None
                for j in range(k1 - k0):
                    if kern(False, *mjargs, before, k0, j, j + 1, False, every, record, N,
                            t_grid, t_prev, dt, inc_prev, win[3], a, scr):  # fmt: skip
                        live.clear()
                    live.step()
            t_prev = float(t_grid[-1])
        if T:  # the end of the last step: its increments and checks
            if kern(native is not None, *mjargs, before, T, 0, 1, True, every, record, N,
                    t_grid, t_prev, dt, win[3], win[3], a, scr) and live is not None:  # fmt: skip
                live.clear()
    finally:
        np.seterr(**err_state)
        if native is not None:
            native.close()
    traj = None
    if record:
        for stop in np.flatnonzero(~np.isnan(dead_at)):
            rows[stop, -(-int(round(dead_at[stop] / dt)) // every) :, 1:] = np.nan
        traj = {name: rows[:, :, i] for i, name in enumerate((*COLUMNS, *MEASURED))}
    causes = []
    plant_causes = inp.plant.causes if native is None else causes_mj
    for b in range(B):
        code = int(cause[b])
        if code == CODE_WARNED:
            causes.append(plant_causes.get(b, "MuJoCo reset the simulation"))
        elif code == CODE_NONFINITE:
            causes.append(NONFINITE_CAUSE)
        elif code in (CODE_STATE, CODE_COMMAND):
            causes.append(bound_cause(dead_x[b], float(u_f_prev[b])))
        else:
            causes.append("")
    events: list[list[tuple[float, str, str]]] = [[] for _ in range(B)]
    if limits[0]:
        limit = win[-2] if win else np.full(B, np.inf)
        for b in range(B):
            for i in range(int(ev_n[b])):
                t_ev, v_ev = float(ev_t[b, i]), float(ev_val[b, i])
                if ev_code[b, i] == EVENT_AUTHORITY:
                    events[b].append((t_ev, "WARN", authority_text(v_ev, float(limit[b]))))
                else:
                    events[b].append((t_ev, "ERROR", stuck_text(v_ev, t_ev)))
        note_unlisted(events, n_exceed)
        acc.stuck_at, acc.stuck_value = det_at, det_sv
    return BatchOutput(acc.results(dead_at), dead_at, traj, causes, events, internal_max)


def _designs(*per_run: np.ndarray) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """The distinct designs of a batch: ``(gidx, rows)``, each array of ``per_run`` (one
    row per run) reduced to one row per distinct design (float64, C-contiguous), run b's
    design being row ``gidx[b]`` (int64).

    A campaign's batch holds a few gains sets over many plants, so its observer and
    controller matrices repeat (2 distinct designs in a batch of 128 runs of the shipped
    robustness campaign): one row per design keeps the kernel's working set in the cache
    between the MuJoCo steps. Two runs share a design when all their rows are equal bit
    for bit, so each run gets exactly its own matrices.
    """
    flat = [np.ascontiguousarray(a, dtype=float) for a in per_run]
    B = flat[0].shape[0]
    key = np.concatenate([a.reshape(B, -1) for a in flat], axis=1)
    _, first, gidx = np.unique(key.view(np.uint64), axis=0, return_index=True,
                               return_inverse=True)  # fmt: skip
    return np.ascontiguousarray(gidx.reshape(B), dtype=np.int64), tuple(
        np.ascontiguousarray(a[first]) for a in flat)


def _window_signals(
    ch: SignalChunk, R: np.ndarray, J: np.ndarray, R_pos: np.ndarray, m: int
) -> tuple[np.ndarray, ...]:
    """The kernel's signal arrays of one window (:class:`ftc.sim.engine.SignalChunk`),
    float64 (bool for the stuck mask) and C-contiguous so that one compiled signature
    serves every call: (u, d_1, qfrc, position increments, noise, gain, add, stuck, stuck
    value, limit, the whole disturbance), computed as :func:`ftc.sim.engine.run_numpy`
    computes them."""
    a = ch.actuator
    B, K = ch.u.shape
    noise = np.zeros((B, K, m)) if ch.noise is None else ch.noise
    c = np.ascontiguousarray
    return (c(ch.u, dtype=float), c(ch.d[:, :, 0], dtype=float),
            c(disturbance_qfrc(R, ch.d, J[..., 0], J[..., 1]), dtype=float),
            c(ch.d @ R_pos.T, dtype=float), c(noise, dtype=float), c(a.gain, dtype=float),
            c(a.add, dtype=float), c(a.stuck, dtype=np.bool_), c(a.stuck_value, dtype=float),
            c(np.broadcast_to(a.limit, (B,)), dtype=float), c(ch.d, dtype=float))  # fmt: skip
