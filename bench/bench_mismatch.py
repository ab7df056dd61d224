"""Benchmark: per-step cost of the mismatch statistics' RK4 kernels vs one MuJoCo step.

A 60 s run at dt = 1 ms of the paper scenario ``c_fault_ftc_design`` (closed loop,
``ftc.suite.batch``; ``--open-loop`` steps the plant open loop with a seeded input instead,
which needs no gain design) gives the trajectory. In the same process this measures,
best of ``--repeat`` (CPU time):

* one ``mujoco.mj_step`` of the plant (a plain loop of ``ctrl`` + ``mj_step``);
* the shadow simulation of that run as ``mismatch_stats`` runs it, compiled
  (:meth:`ftc.sim.mismatch.Kernels.shadow_compiled`), per step, and the same for a batch
  of ``--batch`` runs cut from the trajectory, per run-step;
* the alternatives it replaced, on the same model: the loop over Python floats
  (:meth:`ftc.sim.mismatch.Kernels.shadow_scalar`, general term lists: the path of a
  model of another structure) and numpy over the batch axis
  (:meth:`ftc.sim.mismatch.Kernels.shadow_batch`) with the default suite's 5 runs and
  with ``--batch`` runs;
* the one-step predictions (:meth:`ftc.sim.mismatch.Kernels.step_array`), per step;
* :func:`ftc.sim.mismatch.mismatch_stats` of the run against its own and a +10 % link-mass
  design model (the validation suite's per-run cost of the statistics);
* cold and warm start of the compiled kernel, each in a new process with an empty and
  then a filled cache directory (``XDG_CACHE_HOME`` a temporary directory): CPU time of
  importing numba and of the first call (compile, or load from the cache).

Run: ``.venv/bin/python bench/bench_mismatch.py [--open-loop] [--repeat R] [--batch B]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable

import mujoco
import numpy as np

from ftc.model.disturbance import POSITION_ROWS, position_increment, velocity_accel
from ftc.model.params import Params
from ftc.model.plant import load_model
from ftc.model.ts import PAPER_R, build_ts_model
from ftc.sim.mismatch import (
    BATCH_THRESHOLD,
    Kernels,
    mismatch_stats,
    one_step_predictions,
    plant_trajectory,
    shadow_simulation,
)
from ftc.sim.trajectory import STATE

DT = 1e-3
STEPS = 60_000


def best(fn: Callable[[], object], repeat: int) -> float:
    """Best CPU time [s] of this process over ``repeat`` calls.

    CPU time, not wall time: everything timed here is single-threaded, and other load on
    a shared machine then inflates the figures (and their ratios) much less.
    """
    times = []
    for _ in range(repeat):
        t0 = time.process_time()
        fn()
        times.append(time.process_time() - t0)
    return min(times)


def trajectory(open_loop: bool) -> tuple[dict[str, np.ndarray], Params, np.ndarray, str]:
    """The benchmark's 60 s run: trajectory table, plant parameters, R, description."""
    if not open_loop:
        from ftc.config.scenario import load_scenario
        from ftc.resources import VALIDATION_DIR
        from ftc.suite.batch import run_scenarios
        from ftc.suite.gains import resolve_gains

        path = VALIDATION_DIR / "paper" / "c_fault_ftc_design.toml"
        s = load_scenario(path)
        r = run_scenarios([s], resolve_gains([s]), record=True)[0]
        return r.recorded_trajectory(), s.params, r.design_model.R[0], f"engine run of {s.name}"
    rng = np.random.default_rng(0)
    t = np.arange(STEPS) * DT
    u = 0.5 * np.sin(1.5 * t) + 0.2 * rng.standard_normal(STEPS)
    d = np.repeat(rng.standard_normal(-(-STEPS // 10)), 10)[:STEPS]
    traj = plant_trajectory(u, d, x0=np.array([0.1, 0.0, 0.2, 0.0]), dt=DT)
    return traj, Params(), PAPER_R, "open-loop plant trajectory"


def mj_step_cost(u: np.ndarray, repeat: int) -> float:
    """Seconds per ``ctrl`` + ``mujoco.mj_step`` of the plant (Table 1, RK4, 1 ms)."""
    m = load_model()
    data = mujoco.MjData(m)
    uu = u.tolist()

    def loop() -> None:
        mujoco.mj_resetData(m, data)
        for v in uu:
            data.ctrl[0] = v
            mujoco.mj_step(m, data)

    return best(loop, repeat) / len(uu)


START = """
import json
import time
t0 = time.process_time()
import numpy as np
import ftc.suite.gains  # with ftc.suite.validate: what `ftc validate` has imported
import ftc.suite.validate  # before the statistics (numba's set-up shares scipy.linalg)
from ftc.model.params import Params
from ftc.sim.mismatch import _shadow_flexible_joint, shadow_simulation
t1 = time.process_time()
from ftc.sim.compiled import import_numba
import_numba()
t2 = time.process_time()
z = np.zeros((100, 2))
shadow_simulation(Params(), np.zeros(4), np.ones((100, 1)), z, z, 1e-3)
t3 = time.process_time()
cached = _shadow_flexible_joint.cached
print(json.dumps({"ftc": t1 - t0, "numba": t2 - t1, "first": t3 - t2, "cached": cached}))
"""


def start_costs() -> list[dict]:
    """Cold (empty cache) and warm (cached) start, each in a new process: CPU seconds of
    importing what ``ftc validate`` imports, of importing numba, and of the first kernel
    call (numba's typing and target set-up, then compile or load)."""
    with tempfile.TemporaryDirectory() as tmp:
        env = {k: v for k, v in os.environ.items() if not k.startswith("NUMBA_")}
        env["XDG_CACHE_HOME"] = tmp
        out = []
        for _ in range(2):
            proc = subprocess.run([sys.executable, "-c", START], env=env, check=True,
                                  capture_output=True, text=True)  # fmt: skip
            out.append(json.loads(proc.stdout))
        return out


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--open-loop", action="store_true", help="no engine run (no gain design)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--batch", type=int, default=64, help="runs in the batch shadow simulation")
    args = ap.parse_args()
    if args.batch < BATCH_THRESHOLD:
        ap.error(f"--batch must be at least {BATCH_THRESHOLD}")

    traj, params, R, what = trajectory(args.open_loop)
    T = traj["t"].shape[0]
    x = np.stack([traj[s] for s in STATE], axis=-1)
    u = traj["u_act"][:, None]
    d = traj["d"].reshape(T, -1)
    g = velocity_accel(R, d)
    inc = position_increment(R, d, DT)[:, list(POSITION_ROWS)]
    shadow_simulation(params, x[0], u, g, inc, DT)  # compile, or load from the cache

    starts = start_costs()
    per_mj = mj_step_cost(traj["u_act"], args.repeat)
    per_compiled = best(lambda: shadow_simulation(params, x[0], u, g, inc, DT), args.repeat)
    per_compiled /= T - 1
    nb = args.batch
    tb = T // nb
    xb, ub, gb, ib = (a[: nb * tb].reshape(nb, tb, -1) for a in (x, u, g, inc))
    per_cbatch = best(lambda: shadow_simulation(params, xb[:, 0], ub, gb, ib, DT), args.repeat)
    per_cbatch /= nb * (tb - 1)

    general = Kernels(build_ts_model(params), specialise=False)
    cols = np.concatenate([u, g, inc], axis=-1)[:-1].T.tolist()
    start = tuple(x[0].tolist())
    per_float = best(lambda: general.shadow_scalar(start, cols, DT), 1) / (T - 1)
    fast = Kernels(build_ts_model(params))

    def numpy_batch(n: int) -> float:
        t = T // n
        ugi = np.concatenate([u, g, inc], axis=-1)[: n * t].reshape(n, t, -1)
        c = list(ugi[:, :-1].transpose(2, 1, 0))
        outs = list(np.empty((4, t, n)))
        x0 = list(x[: n * t : t].T)
        return best(lambda: fast.shadow_batch(x0, c, DT, outs), 1) / (n * (t - 1))

    per_np5, per_npb = numpy_batch(5), numpy_batch(nb)
    pred_args = (x[:-1], u[:-1], g[:-1], inc[:-1], DT)
    per_pred = best(lambda: one_step_predictions(params, *pred_args), args.repeat) / (T - 1)
    design = params.scaled({"m": 1.1})
    stats = best(lambda: mismatch_stats(traj, params, DT, R, design_params=design), args.repeat)

    print(f"trajectory: {what}, {T} steps of {DT} s (CPU time, best of {args.repeat})")
    print(f"mujoco.mj_step (ctrl + mj_step):        {per_mj * 1e6:7.3f} us/step")
    for name, cost, unit in (
        ("shadow, compiled (one run)", per_compiled, "step"),
        (f"shadow, compiled, batch of {nb}", per_cbatch, "run-step"),
        ("shadow, Python floats (general rows)", per_float, "step"),
        ("shadow, numpy over a batch of 5", per_np5, "run-step"),
        (f"shadow, numpy over a batch of {nb}", per_npb, "run-step"),
        ("one-step predictions (vectorised)", per_pred, "step"),
    ):
        print(f"{name + ':':39s} {cost * 1e6:7.3f} us/{unit:8s} = {cost / per_mj:6.3f} x mj_step")
    print(f"compiled shadow vs Python floats: {per_float / per_compiled:5.1f} x faster; "
          f"vs numpy over 5 runs {per_np5 / per_compiled:5.1f} x")  # fmt: skip
    print(f"mismatch_stats, plant + design model:   {stats * 1e3:7.1f} ms for the run "
          f"= {stats / (per_mj * T):6.3f} x the run's mj_steps")  # fmt: skip
    for name, st in zip(("cold (empty cache)", "warm (cached)"), starts, strict=True):
        print(f"start, {name + ':':19s} import ftc.suite.* {st['ftc']:5.2f} s, "
              f"import numba {st['numba']:5.2f} s, first call {st['first']:5.2f} s CPU "
              f"(cache on disk: {st['cached']})")  # fmt: skip


if __name__ == "__main__":
    main()
