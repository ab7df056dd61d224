"""Prototype of a compiled per-step kernel for the closed loop (a spike, NOT yet the engine).

:func:`run_kernel` runs the default closed loop of :func:`ftc.sim.engine.run_batch` with
ONE numba-compiled call per step for the whole batch (:func:`_step`, ``njit``,
``cache=True``, no fastmath) around ONE MuJoCo call per step for the whole batch: a
``mujoco.batch.Batch`` whose state rows the kernel reads and writes in place
(``stepper="batch"``) or :meth:`ftc.model.plant.BatchPlant.step` (``stepper="plant"``).
The kernel does, per scenario, everything the engine does per step but the MuJoCo step:
the measurement, the memberships, the blend of the packed vertex matrices, the observer
output and the fault estimate (the exact sum of (7)), the law (8) with its algebraic loop
solved exactly for ``p = 1``, the actuator model, the RK4 step of ``[x_r; z; q]``, the
integral ``x_I``, the divergence checks (bounds, non-finite values, MuJoCo warnings) and
the online metric sums of :class:`ftc.sim.metrics.MetricAccumulator` (whose
:meth:`~ftc.sim.metrics.MetricAccumulator.results` then gives the metrics).

Measured (``bench/bench_kernel.py``, ``docs/speed.md``): trajectories equal
:func:`ftc.sim.engine.run_batch`'s to about 1e-13 relative, not bit for bit: the kernel's
mat-vecs sum in a fixed order without FMA, numpy's batched matmul goes through BLAS
kernels with their own order (``tests/test_kernel_prototype.py``).

Not wired into the engine. Missing before it can replace the engine's step:

* the features of the engine under rewrite: a control period with zero-order hold,
  input and measurement delays, sensor faults, triggers and detection;
* the limit-aware law of :mod:`ftc.control.antiwindup` (saturated command,
  back-calculation, the stuck detector and its events): runs with a finite voltage
  limit are refused here;
* the ``ideal`` and ``filtered`` derivative variants (refused), stuck actuator windows
  (refused), ``p > 1`` (the algebraic loop needs a small LU solve);
* MuJoCo warning texts: a warned run is stopped with a generic cause;
* a numba dependency in ``pyproject.toml`` (the kernel imports numba on first use).
"""

from __future__ import annotations

import ctypes
import importlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

from ftc import FTCError
from ftc.model.disturbance import disturbance_qfrc
from ftc.model.plant import CONTROL_SPEC, STATE_SPEC, fullphysics_from_x
from ftc.sim.engine import ANGLE_BOUND, CHUNK, COMMAND_BOUND, RATE_BOUND, BatchInputs, BatchOutput
from ftc.sim.metrics import MetricAccumulator
from ftc.sim.trajectory import COLUMNS

#: Why a run stopped, by the code the kernel records (:func:`run_kernel` gives the text).
CAUSES = (
    "",
    "MuJoCo warned (unstable simulation)",
    "a non-finite actuator input or controller / observer state",
    "a plant state beyond its bound or non-finite",
    "command u_f beyond its bound",
)


def _step(
    first, t_fin, t, dt, live_t, j, fin_j, rec_row,  # step control
    phys, xcols, tcol, warn, ctrl_out, qfrc_out,  # MuJoCo side
    u_w, d0_w, qfrc_w, inc_w, noise_w, gain_w, add_w, limit,  # signals of the window
    C, ICT2, T2, H, sigma, packed, on, lo, hi, fmD, fmb, bound,  # matrices
    w, xI, gphi, alive, dead_at, cause, u_f_prev, u_act_prev,  # loop state
    ws, first_end, last_start, count, win_sq, win_max, run_sq, run_max, total,  # metrics
    out_steps, first_sq, last_sq, u_f_max, fhat_max, internal_max, rows,
):  # fmt: skip
    """One step for every scenario; see the module docstring (compiled by numba).

    First the end of the previous step (unless ``first``): the disturbance's position
    increment ``inc_w[:, fin_j]`` added to the plant state, the divergence checks at
    ``t`` (a stopped run is frozen at rest). Then, unless ``j < 0`` (the final call),
    step ``j`` of the window at time ``t``: the law, the software states over the step,
    the metrics, and the plant's input written into ``ctrl_out`` / ``qfrc_out``.
    """
    B = w.shape[0]
    m, n = C.shape
    p = 1
    nI = xI.shape[1]
    nw = 2 * n + p
    x = np.empty(n)
    y = np.empty(m)
    xhat = np.empty(n)
    ey = np.empty(m)
    eyr = np.empty(m)
    fl = np.empty(packed.shape[2])
    kin = np.empty(m + nI + p + m)
    Mf = np.zeros((nw, nw))
    cin = np.empty(1 + p + m + p)
    c = np.empty(nw)
    k1 = np.empty(nw)
    k2 = np.empty(nw)
    k3 = np.empty(nw)
    k4 = np.empty(nw)
    tmp = np.empty(nw)
    GPhiC = np.empty(n)
    e = np.empty(win_sq.shape[1])
    internal = np.empty(internal_max.shape[1])
    # offsets of the packed blocks M (2n, 2n), Cin (2n, nc), K (p, nK), GPhi (p, m), Bm (n, p)
    nc = 1 + p + m + p
    oM = 0
    oC = oM + 4 * n * n
    oK = oC + 2 * n * nc
    nK = m + nI + p + m
    oG = oK + p * nK
    oB = oG + p * m
    for b in range(B):
        if not first:
            for i in range(2):
                phys[b, xcols[2 * i]] += inc_w[b, fin_j, i]
            if alive[b]:
                code = 0
                for i in range(warn.shape[1]):
                    if warn[b, i] != 0:
                        code = 1
                        warn[b, i] = 0
                s = u_act_prev[b] + xI[b].sum() + w[b].sum()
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
                    alive[b] = False
                    dead_at[b] = t_fin
                    cause[b] = code
                    phys[b, tcol] = 0.0
                    for i in range(n):
                        phys[b, xcols[i]] = 0.0
                    w[b, :] = 0.0
                    xI[b, :] = 0.0
        if j < 0:
            continue
        live = 1.0 if alive[b] else 0.0
        for i in range(n):
            x[i] = phys[b, xcols[i]]
        for r in range(m):
            acc = 0.0
            for i in range(n):
                acc += x[i] * C[r, i]
            y[r] = acc + noise_w[b, j, r]
        theta_l = y[2]
        a = theta_l / np.pi
        yy = np.pi * (a if a != 0.0 else 1.0e-20)
        xi = math.sin(yy) / yy
        xc = min(max(xi, lo), hi)
        mu0 = (xc - lo) / (hi - lo)
        mu1 = 1.0 - mu0
        for q in range(fl.shape[0]):
            fl[q] = 0.0 + mu0 * packed[b, 0, q] + mu1 * packed[b, 1, q]
        # observer output, e_y, fault estimate
        for r in range(n):
            acc = 0.0
            for i in range(m):
                acc += T2[b, r, i] * y[i]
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
        for r in range(m):
            acc = 0.0
            for i in range(n):
                acc += w[b, i] * C[r, i]
            eyr[r] = acc - y[r]
        u = u_w[b, j]
        # law (8): rhs = C (x_r' - A xhat - B (fhat + u)), gain = C B
        for r in range(n):
            ax = 0.0
            axh = 0.0
            for i in range(n):
                ax += fl[oM + r * 2 * n + i] * w[b, i]
                axh += fl[oM + r * 2 * n + i] * xhat[i]
            bm = fl[oB + r]
            tmp[r] = ((ax + bm * u) - axh) - bm * (fhat + u)
        den = 1.0
        kd = 0.0
        for i in range(m):
            cb = 0.0
            for r in range(n):
                cb += C[i, r] * fl[oB + r]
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
            kin[m + nI + p + i] = acc
        acc = 0.0
        for i in range(nK):
            acc += fl[oK + i] * kin[i]
        v = acc / den
        u_f = u + on[b] * v
        u_c = u_f
        ua = gain_w[b, j] * (u_c if alive[b] else 0.0) + add_w[b, j]
        u_act = min(max(ua, -limit[b]), limit[b])
        if rec_row >= 0:
            _record(rows[b, rec_row], t, x, w[b], xhat, u, u_f, u_act, u_c, fhat, d0_w[b, j],
                    xi, mu0, mu1, theta_l)  # fmt: skip
        # metrics (MetricAccumulator.add / add_limits)
        win = live * (1.0 if t >= ws[b] else 0.0)
        f = u_act - u_c
        feq = 0.0
        for i in range(n):
            feq += fmD[b, i] * x[i]
        feq = feq + fmb[b] * u_act - u_c
        for r in range(m):
            acc = 0.0
            for i in range(n):
                acc += (w[b, i] - x[i]) * C[r, i]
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
        rr1 = (u_c - u) * live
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
        fhat_max[b] = max(fhat_max[b], live * abs(fhat))
        for i in range(nw):
            internal[i] = abs(w[b, i])
        for i in range(nI):
            internal[nw + i] = abs(xI[b, i])
        for i in range(m):
            internal[nw + nI + i] = 0.0
        internal[nw + nI + m] = abs(fhat)
        for i in range(n):
            internal[nw + nI + m + 1 + i] = abs(xhat[i])
        for i in range(internal.shape[0]):
            internal_max[b, i] = max(internal_max[b, i], internal[i] if alive[b] else 0.0)
        # the plant's input
        ctrl_out[b] = u_act if alive[b] else 0.0
        qfrc_out[b, 0] = qfrc_w[b, j, 0]
        qfrc_out[b, 1] = qfrc_w[b, j, 1]
        # [x_r; z; q] over the step: Mfull, c, RK4 (engine.run_batch, step 5)
        sg = sigma[b]
        for r in range(m):
            acc = 0.0
            for i in range(m):
                acc += ICT2[r, i] * y[i]
            tmp[r] = acc
        eyy = 0.0
        for i in range(m):
            eyy += fl[oG + i] * tmp[i]
        for i in range(n):
            acc = 0.0
            for r in range(m):
                acc += fl[oG + r] * C[r, i]
            GPhiC[i] = acc
        for r in range(2 * n):
            for i in range(2 * n):
                Mf[r, i] = fl[oM + r * 2 * n + i]
        for r in range(n):
            Fr = fl[oC + (n + r) * nc + nc - 1]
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
        _rk4(Mf, c, w[b], dt, k1, k2, k3, k4, tmp)
        for i in range(nI):
            acc = 0.0
            for r in range(m):
                acc += H[b, i, r] * eyr[r]
            xI[b, i] = xI[b, i] + dt * acc
        for i in range(m):
            gphi[b, i] = fl[oG + i]
        u_f_prev[b] = u_f
        u_act_prev[b] = u_act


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


def _record(row, t, x, wb, xhat, u, u_f, u_act, u_c, fhat, d0, xi, mu0, mu1, theta_l):
    """One trajectory row in the order of :data:`ftc.sim.trajectory.COLUMNS`."""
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
    row[o + 3] = u_act - u_c
    row[o + 4] = fhat
    row[o + 5] = d0
    row[o + 6] = xi
    row[o + 7] = mu0
    row[o + 8] = mu1
    row[o + 9] = 1.0 if abs(theta_l) <= np.pi / 2 else 0.0
    row[o + 10] = u_c


#: numba intrinsics calling a C function by address, made by :func:`compiled`.
_call_step: Any = None
_call_state: Any = None


def _window(fns, maddr, daddr, timestep, specs, row, crow, k0, K, every, record, t_done,
            t_grid, dt, inc_prev, mj, win, consts, state, metric):  # fmt: skip
    """Steps ``k0 .. k0 + K - 1`` (one signal window) in one compiled call: per step
    :func:`_step` for the batch, then MuJoCo's ``mj_setState`` / ``mj_step`` /
    ``mj_getState`` of ``libmujoco`` called by address for each scenario (its own model
    and data), as ``rollout`` does; a reset is seen from the time stamp
    (:class:`ftc.model.plant.BatchPlant`). Returns the time at the end of the window."""
    phys, ctrl, qfrc, warn = mj[0], mj[4], mj[5], mj[3]
    B = phys.shape[0]
    for j in range(K):
        k = k0 + j
        t = t_grid[j]
        rec_row = k // every if record and k % every == 0 else -1
        if j > 0:
            _step(k == 0, t_done, t, dt, k > 0, j, j - 1, rec_row, *mj, *win[:3], win[7],  # type: ignore[call-arg]
                  *win[3:7], *consts, *state, *metric)  # fmt: skip
        else:
            _step(k == 0, t_done, t, dt, k > 0, j, inc_prev.shape[1] - 1, rec_row, *mj,  # type: ignore[call-arg]
                  *win[:3], inc_prev, *win[3:7], *consts, *state, *metric)  # fmt: skip
        for b in range(B):
            for i in range(5):
                row[i] = phys[b, i]
            _call_state(fns[1], maddr[b], daddr[b], row, specs[0])
            crow[0] = ctrl[b]
            crow[1] = qfrc[b, 0]
            crow[2] = qfrc[b, 1]
            _call_state(fns[1], maddr[b], daddr[b], crow, specs[1])
            _call_step(fns[0], maddr[b], daddr[b])
            _call_state(fns[2], maddr[b], daddr[b], row, specs[0])
            warn[b, 0] = 1 if row[0] != phys[b, 0] + timestep[b] else 0
            for i in range(5):
                phys[b, i] = row[i]
        t_done = t + dt
    return t_done


def _intrinsics(numba: Any) -> tuple[Any, Any]:
    """numba intrinsics calling a C function by address: ``f(m, d)`` and
    ``f(m, d, double* state, int spec)`` (mj_step, mj_setState / mj_getState)."""
    ir = importlib.import_module("llvmlite.ir")
    types = numba.types
    vp = ir.IntType(8).as_pointer()

    @numba.extending.intrinsic
    def call_step(typingctx, f, m, d):
        def codegen(context, builder, signature, args):
            fty = ir.FunctionType(ir.VoidType(), [vp, vp])
            fp = builder.inttoptr(args[0], fty.as_pointer())
            builder.call(fp, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp)])
            return context.get_dummy_value()

        return types.void(types.int64, types.int64, types.int64), codegen

    @numba.extending.intrinsic
    def call_state(typingctx, f, m, d, arr, spec):
        def codegen(context, builder, signature, args):
            dp = ir.DoubleType().as_pointer()
            fty = ir.FunctionType(ir.VoidType(), [vp, vp, dp, ir.IntType(32)])
            fp = builder.inttoptr(args[0], fty.as_pointer())
            ary = context.make_array(signature.args[3])(context, builder, args[3])
            data = builder.bitcast(ary.data, dp)
            spec32 = builder.trunc(args[4], ir.IntType(32))
            builder.call(fp, [builder.inttoptr(args[1], vp), builder.inttoptr(args[2], vp),
                              data, spec32])  # fmt: skip
            return context.get_dummy_value()

        sig = types.void(types.int64, types.int64, types.int64, arr, types.int64)
        return sig, codegen

    return call_step, call_state


_COMPILED: dict[str, Any] = {}


def available() -> bool:
    """True when numba can be imported (the kernel needs it)."""
    try:
        importlib.import_module("numba")
    except ImportError:
        return False
    return True


def compiled() -> Callable[..., None]:
    """The numba-compiled :func:`_step` (``njit(cache=True)``, no fastmath): compiled
    or loaded from numba's cache on the first call of a process."""
    if "step" not in _COMPILED:
        try:
            numba = importlib.import_module("numba")
        except ImportError:
            raise FTCError("the compiled kernel needs numba (pip install numba)") from None
        importlib.import_module("numba.extending")
        g = globals()
        g["_call_step"], g["_call_state"] = _intrinsics(numba)
        for name in ("_mv", "_rk4", "_record", "_step", "_window"):
            g[name] = numba.njit(cache=True)(g[name])
        _COMPILED["step"] = g["_step"]
        _COMPILED["window"] = g["_window"]
    return _COMPILED["step"]


@dataclass
class _Stepper:
    """Where the kernel reads the plant state and writes the plant's input, and how
    MuJoCo is stepped (one call for the batch)."""

    phys: np.ndarray  # (B, >= 5) rows with [time, qpos0, qpos1, qvel0, qvel1] at 0..4
    ctrl: np.ndarray  # (B,) voltage
    qfrc: np.ndarray  # (B, 2) generalised forces
    warn: np.ndarray  # (B, nw) int warning counters, nonzero: MuJoCo warned
    step: Callable[[], None]


def _batch_stepper(inp: BatchInputs, x0: np.ndarray, raw: bool) -> _Stepper:
    """The kernel on the state rows of the plant's ``mujoco.batch.Batch`` in place."""
    batch = inp.plant._batch
    if batch is None:
        raise FTCError("stepper='batch' needs a BatchPlant running on mujoco.batch")
    st = fullphysics_from_x(x0)
    batch.bind("time")[:] = st[:, 0]
    batch.bind("qpos")[:] = st[:, 1:3]
    batch.bind("qvel")[:] = st[:, 3:5]
    warn = batch.warning[:, :, 1]
    step: Callable[[], None] = batch.step
    if raw:  # the C++ call itself, without the wrapper's argument handling
        b_ = batch._b

        def step() -> None:
            nfail = b_.step(None, 1, 0)
            if nfail:
                batch._check(None, nfail)

    return _Stepper(batch.state, batch.bind("ctrl")[:, 0], batch.bind("qfrc_applied"), warn, step)


def _plant_stepper(inp: BatchInputs, x0: np.ndarray) -> _Stepper:
    """The kernel around :meth:`ftc.model.plant.BatchPlant.step` (copies in and out)."""
    B = x0.shape[0]
    s = _Stepper(fullphysics_from_x(x0), np.zeros(B), np.zeros((B, 2)),
                 np.zeros((B, 1), dtype=np.int32), lambda: None)  # fmt: skip
    plant = inp.plant

    def step() -> None:
        s.phys[:] = plant.step(s.phys, s.ctrl, s.qfrc)
        s.warn[:, 0] = 0 if plant.unstable is None else plant.unstable

    s.step = step
    return s


def run_kernel(
    inp: BatchInputs, record: bool = False, record_every: int = 1, stepper: str = "batch"
) -> BatchOutput:
    """:func:`ftc.sim.engine.run_batch` for the default loop, one compiled call per step.

    ``stepper``: ``"batch"`` (the kernel works on the state rows of the plant's
    ``mujoco.batch.Batch``, stepped by ``Batch.step``), ``"batch-raw"`` (the same, calling
    the C++ binding's step directly), ``"plant"`` (around
    :meth:`ftc.model.plant.BatchPlant.step`) or ``"compiled"`` (a whole signal window in
    one compiled call, MuJoCo stepped from inside it: :func:`_window`). Refuses
    (FTCError) what the kernel does not implement yet (the module docstring's list).
    ``events`` stay empty; a stopped run's cause is one of :data:`CAUSES`.
    """
    kern = compiled()
    mats, dt = inp.mats, inp.dt
    src = inp.source()
    B, T = inp.Jm.shape[0], src.steps
    C = np.ascontiguousarray(mats.C, dtype=float)
    m, n = C.shape
    p = mats.B_all.shape[-1]
    if p != 1:
        raise FTCError(f"the kernel handles one input channel, not p = {p}")
    if np.any(inp.derivative != "model"):
        raise FTCError("the kernel implements the 'model' derivative only")
    if inp.anti_windup is not None and bool(np.any(inp.anti_windup & inp.controller_on)):
        raise FTCError("the kernel does not implement the limit-aware law yet")
    if mats.model.premise.index != 2 or mats.model.premise.name != "sin(x3)/x3":
        raise FTCError("the kernel implements the premise sin(x3)/x3 only")
    ICT2 = np.eye(m) - C @ mats.T2[0]
    if not all(np.array_equal(np.eye(m) - C @ t2, ICT2) for t2 in mats.T2):
        raise FTCError("the kernel needs one T2 for the batch (I - C T2 shared)")
    mats.check_assumption4()
    x0 = np.ascontiguousarray(np.broadcast_to(inp.x0, (B, n)), dtype=float)
    if stepper in ("batch", "batch-raw"):
        s = _batch_stepper(inp, x0, raw=stepper == "batch-raw")
    elif stepper in ("plant", "compiled"):
        s = _plant_stepper(inp, x0)
    else:
        raise FTCError(
            f"stepper={stepper!r}: expected 'batch', 'batch-raw', 'plant' or 'compiled'"
        )
    T2 = np.ascontiguousarray(mats.T2)
    w = np.concatenate([x0, x0 - (T2 @ (x0 @ C.T)[..., None])[..., 0], np.zeros((B, p))],
                       axis=1)  # fmt: skip
    nI = mats.H.shape[1]
    xI = np.zeros((B, nI))
    gphi = np.zeros((B, m))
    alive = np.ones(B, dtype=bool)
    dead_at = np.full(B, np.nan)
    cause = np.zeros(B, dtype=np.int64)
    u_f_prev, u_act_prev = np.zeros(B), np.zeros(B)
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
    rows = np.full((B, -(-T // every) if record else 0, len(COLUMNS)), np.nan)
    packed = np.ascontiguousarray(mats.packed)
    H = np.ascontiguousarray(mats.H)
    sigma = np.ascontiguousarray(mats.sigma, dtype=float)
    consts = (C, ICT2, T2, H, sigma, packed, on, lo, hi, fmD, fmb, bound)
    state = (w, xI, gphi, alive, dead_at, cause, u_f_prev, u_act_prev)
    metric = (acc.ws, acc.first_end, acc.last_start, acc.count, acc.win_sq, acc.win_max,
              acc.run_sq, acc.run_max, acc.total, acc.out_steps, acc.first_sq, acc.last_sq,
              acc.u_f_max, acc.fhat_max, internal_max, rows)  # fmt: skip
    mj = (s.phys, np.array([1, 3, 2, 4]), 0, s.warn, s.ctrl, s.qfrc)
    lp = _Loop(src, T, dt, every, record, mj, consts, state, metric, inp.R, J, R_pos, m)
    err_state = np.seterr(over="ignore", invalid="ignore")
    if stepper == "compiled":
        t_done, k0, win = _run_compiled(inp, lp)
    else:
        t_done, k0, win = _run_per_step(kern, s, lp)
    if T:
        kern(False, t_done, t_done, dt, True, -1, T - 1 - k0, -1, *mj, *win[:3], win[7],
             *win[3:7], *consts, *state, *metric)  # fmt: skip
    np.seterr(**err_state)
    traj = None
    if record:
        for b in np.flatnonzero(~np.isnan(dead_at)):
            rows[b, -(-int(round(dead_at[b] / dt)) // every) :, 1:] = np.nan
        traj = {name: rows[:, :, i] for i, name in enumerate(COLUMNS)}
    causes = [CAUSES[int(c)] for c in cause]
    return BatchOutput(acc.results(dead_at), dead_at, traj, causes,
                       [[] for _ in range(B)], internal_max)  # fmt: skip



@dataclass
class _Loop:
    """What every step of :func:`run_kernel` passes to the compiled kernel."""

    src: Any
    T: int
    dt: float
    every: int
    record: bool
    mj: tuple[Any, ...]
    consts: tuple[Any, ...]
    state: tuple[Any, ...]
    metric: tuple[Any, ...]
    R: np.ndarray
    J: np.ndarray
    R_pos: np.ndarray
    m: int

    def window(self, k0: int, k1: int) -> tuple[np.ndarray, ...]:
        """The kernel's signal arrays of steps ``k0 .. k1 - 1``: (u, d_1, qfrc, noise,
        gain, add, limit, position increments), as :func:`ftc.sim.engine.run_batch`
        computes them."""
        ch = self.src.chunk(k0, k1)
        a = ch.actuator
        if a.stuck.any():
            raise FTCError("the kernel does not implement stuck actuators yet")
        B = ch.u.shape[0]
        noise = np.zeros((B, k1 - k0, self.m)) if ch.noise is None else ch.noise
        c = np.ascontiguousarray
        J = self.J
        return (c(ch.u, dtype=float), c(ch.d[:, :, 0], dtype=float),
                c(disturbance_qfrc(self.R, ch.d, J[..., 0], J[..., 1])), c(noise, dtype=float),
                c(a.gain, dtype=float), c(a.add, dtype=float), c(a.limit, dtype=float),
                c(ch.d @ self.R_pos.T))  # fmt: skip


def _run_per_step(
    kern: Callable[..., None], s: _Stepper, lp: _Loop
) -> tuple[float, int, tuple[np.ndarray, ...]]:
    """The Python loop: one compiled call and one MuJoCo call per step. Returns the time
    at the end of the run, the first step of the last window and its arrays."""
    k0 = k1 = 0
    win: tuple[np.ndarray, ...] = ()
    inc_prev = np.zeros((lp.state[0].shape[0], 1, 2))
    t_grid: np.ndarray = np.zeros(1)
    t_done = 0.0
    for k in range(lp.T):
        if k == k1:
            k0, k1 = k, min(k + CHUNK, lp.T)
            if win:
                inc_prev = win[7]
            win = lp.window(k0, k1)
            t_grid = np.arange(k0, k1) * lp.dt
        j = k - k0
        inc_fin, fin_j = (win[7], j - 1) if j > 0 else (inc_prev, inc_prev.shape[1] - 1)
        rec_row = k // lp.every if lp.record and k % lp.every == 0 else -1
        t = float(t_grid[j])
        kern(k == 0, t_done, t, lp.dt, k > 0, j, fin_j, rec_row, *lp.mj,
             *win[:3], inc_fin, *win[3:7], *lp.consts, *lp.state, *lp.metric)  # fmt: skip
        s.step()
        t_done = t + lp.dt
    return t_done, k0, win


def _run_compiled(inp: BatchInputs, lp: _Loop) -> tuple[float, int, tuple[np.ndarray, ...]]:
    """One compiled call per signal window (:func:`_window`), MuJoCo stepped inside it on
    one MjData per scenario's own model."""
    window = _COMPILED["window"]
    lib = ctypes.CDLL(str(next(Path(mujoco.__file__).parent.glob("libmujoco.so*"))))
    fns = np.array([ctypes.cast(f, ctypes.c_void_p).value
                    for f in (lib.mj_step, lib.mj_setState, lib.mj_getState)])  # fmt: skip
    models = inp.plant.models
    datas = [mujoco.MjData(mo) for mo in models]
    maddr = np.array([mo._address for mo in models])
    daddr = np.array([d._address for d in datas])
    timestep = np.array([mo.opt.timestep for mo in models])
    specs = np.array([int(STATE_SPEC), int(CONTROL_SPEC)])
    row, crow = np.zeros(5), np.zeros(3)
    win: tuple[np.ndarray, ...] = ()
    inc_prev = np.zeros((maddr.shape[0], 1, 2))
    t_done = 0.0
    k0 = 0
    for k0 in range(0, lp.T, CHUNK):
        k1 = min(k0 + CHUNK, lp.T)
        if win:
            inc_prev = win[7]
        win = lp.window(k0, k1)
        t_grid = np.arange(k0, k1) * lp.dt
        t_done = window(fns, maddr, daddr, timestep, specs, row, crow, k0, k1 - k0, lp.every,
                        lp.record, t_done, t_grid, lp.dt, inc_prev, lp.mj, win, lp.consts,
                        lp.state, lp.metric)  # fmt: skip
    del datas  # kept alive until here: the compiled calls use their addresses
    return t_done, k0, win
