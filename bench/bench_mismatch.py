"""Benchmark: per-step cost of the mismatch statistics' RK4 kernels vs one MuJoCo step.

A 60 s run at dt = 1 ms of the paper scenario ``c_fault_ftc_design`` (closed loop,
``ftc.suite.batch``; ``--open-loop`` steps the plant open loop with a seeded input instead,
which needs no gain design) gives the trajectory. In the same process this measures,
best of ``--repeat`` (CPU time):

* one ``mujoco.mj_step`` of the plant (a plain loop of ``ctrl`` + ``mj_step``);
* the scalar shadow simulation of that run (:meth:`ftc.sim.mismatch.Kernels.shadow_scalar`,
  one loop over Python floats), per step;
* the batch shadow simulation (:meth:`ftc.sim.mismatch.Kernels.shadow_batch`, numpy over the
  batch axis) of ``--batch`` runs cut from the trajectory, per run-step;
* the one-step predictions (:meth:`ftc.sim.mismatch.Kernels.step_array`), per step;
* :func:`ftc.sim.mismatch.mismatch_stats` of the run against its own and a +10 % link-mass
  design model (the validation suite's per-run cost of the statistics).

Run: ``.venv/bin/python bench/bench_mismatch.py [--open-loop] [--repeat R] [--batch B]``.
"""

from __future__ import annotations

import argparse
import time
from collections.abc import Callable

import mujoco
import numpy as np

from ftc.model.disturbance import POSITION_ROWS, position_increment, velocity_accel
from ftc.model.params import Params
from ftc.model.plant import load_model
from ftc.model.ts import PAPER_R
from ftc.sim.mismatch import (
    BATCH_THRESHOLD,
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


def main() -> None:
    ap = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    ap.add_argument("--open-loop", action="store_true", help="no engine run (no gain design)")
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--batch", type=int, default=64, help="runs in the batch shadow simulation")
    args = ap.parse_args()
    if args.batch < BATCH_THRESHOLD:
        ap.error(f"--batch must be at least {BATCH_THRESHOLD} (below, runs go one by one)")

    traj, params, R, what = trajectory(args.open_loop)
    T = traj["t"].shape[0]
    x = np.stack([traj[s] for s in STATE], axis=-1)
    u = traj["u_act"][:, None]
    d = traj["d"].reshape(T, -1)
    g = velocity_accel(R, d)
    inc = position_increment(R, d, DT)[:, list(POSITION_ROWS)]

    per_mj = mj_step_cost(traj["u_act"], args.repeat)
    per_scalar = best(lambda: shadow_simulation(params, x[0], u, g, inc, DT), args.repeat)
    per_scalar /= T - 1
    nb = args.batch
    tb = T // nb
    xb, ub, gb, ib = (a[: nb * tb].reshape(nb, tb, -1) for a in (x, u, g, inc))
    per_batch = best(lambda: shadow_simulation(params, xb[:, 0], ub, gb, ib, DT), args.repeat)
    per_batch /= nb * (tb - 1)
    pred_args = (x[:-1], u[:-1], g[:-1], inc[:-1], DT)
    per_pred = best(lambda: one_step_predictions(params, *pred_args), args.repeat) / (T - 1)
    design = params.scaled({"m": 1.1})
    stats = best(lambda: mismatch_stats(traj, params, DT, R, design_params=design), args.repeat)

    print(f"trajectory: {what}, {T} steps of {DT} s")
    print(f"mujoco.mj_step (ctrl + mj_step):        {per_mj * 1e6:7.3f} us/step")
    for name, cost, unit in (
        ("shadow, scalar (one run)", per_scalar, "step"),
        (f"shadow, batch of {nb} x {tb} steps", per_batch, "run-step"),
        ("one-step predictions (vectorised)", per_pred, "step"),
    ):
        print(f"{name + ':':39s} {cost * 1e6:7.3f} us/{unit:8s} = {cost / per_mj:5.2f} x mj_step")
    print(f"mismatch_stats, plant + design model:   {stats * 1e3:7.1f} ms for the run "
          f"= {stats / (per_mj * T):5.2f} x the run's mj_steps")  # fmt: skip


if __name__ == "__main__":
    main()
