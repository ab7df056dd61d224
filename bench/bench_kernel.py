"""Benchmark: what each part of the closed loop costs per scenario-step, the numpy loop and
the compiled kernel (:mod:`ftc.sim.kernel`), measured in one run on this machine.

Rows (microseconds per scenario-step, wall and CPU time; ratios to (a) and (c)):

(a)  a bare ``mujoco.mj_step`` Python loop on the ftc plant (``ftc.model.plant.load_model``);
(b)  :meth:`ftc.model.plant.BatchPlant.step` with a fixed input (the engine's MuJoCo cost),
     and the ways of stepping MuJoCo for a batch from Python: the in-place rows of
     :meth:`ftc.model.plant.BatchPlant.live` (the kernel's stepper), ``rollout`` with
     ``nstep=1``, a loop of ``mj_step`` over B MjData;
(c)  ``mujoco.rollout`` of the same plants with precomputed controls, nstep = the whole run,
     one thread (the campaign reference);
(d)  :func:`ftc.sim.engine.run_numpy` (the numpy loop) on 5 s of ``c_fault_ftc_design``
     (B seeds);
(e)  :func:`ftc.sim.kernel.run_kernel` on the same batch;
plus the kernel's compile time with an empty numba cache (cold) and from the cache (warm),
each in a fresh process. Every row runs with MuJoCo's profiler timers off, as the engine
steps it (:func:`ftc.model.timers.timers_off`); (a0) is (a) with them on, as MuJoCo is
imported.

    .venv/bin/python bench/bench_kernel.py [--batches 5 64] [--duration 5]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from ftc.model.plant import CONTROL_SPEC, BatchPlant, fullphysics_from_x, load_model
from ftc.model.timers import timers_off
from ftc.sim import kernel
from ftc.sim.engine import run_numpy
from ftc.suite.batch import prepare
from ftc.suite.gains import resolve_gains
from ftc.suite.validate import collect_scenarios

COLD_SNIPPET = """
import time
from bench_kernel import batch_inputs
from ftc.sim import kernel
inp = batch_inputs(1, 0.01)
t0 = time.perf_counter(); c0 = time.process_time()
kernel.run_kernel(inp)
print(time.perf_counter() - t0, time.process_time() - c0)
"""


def timed(fn: Callable[[], object]) -> tuple[float, float]:
    """Wall and CPU seconds of one call."""
    t0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


def batch_inputs(B: int, duration: float):
    """Engine inputs for B copies of the paper's scenario c (seeds 1..B), shortened."""
    sc = next(s for s in collect_scenarios([]) if s.name == "c_fault_ftc_design")
    sc = replace(sc, duration=duration)
    gains = resolve_gains([sc])
    scen = [replace(sc, seed=1 + b) for b in range(B)]
    return prepare(scen, gains * B)[0]


def mj_loop(n: int) -> Callable[[], None]:
    m = load_model()
    d = mujoco.MjData(m)

    def run() -> None:
        for k in range(n):
            d.ctrl[0] = 0.1 * np.sin(1.5 * k * 1e-3)
            mujoco.mj_step(m, d)

    return run


def batch_steppers(B: int, n: int) -> dict[str, Callable[[], None]]:
    """The ways of stepping B plants one step at a time from Python, n steps each."""
    models = [load_model() for _ in range(B)]
    plant = BatchPlant(models)
    state = fullphysics_from_x(np.zeros((B, 4)))
    u = np.full(B, 0.1)
    qfrc = np.zeros((B, 2))
    live = plant.live(state)
    datas = [mujoco.MjData(m) for m in models]
    one = [mujoco.MjData(models[0])]
    ctrl = np.zeros((B, 1, 3))
    ctrl[:, 0, 0] = 0.1
    st = np.empty((B, 1, 5))

    def plant_step() -> None:
        s = state
        for _ in range(n):
            s = plant.step(s, u, qfrc)

    def live_step() -> None:
        for _ in range(n):
            live.step()

    def rollout1() -> None:
        s = state
        for _ in range(n):
            mj_rollout.rollout(models, one, s, ctrl, control_spec=CONTROL_SPEC, nstep=1,
                               state=st, skip_checks=True)  # fmt: skip
            s = st[:, 0, :]

    def mj_over_b() -> None:
        for _ in range(n):
            for m, d in zip(models, datas, strict=True):
                d.ctrl[0] = 0.1
                mujoco.mj_step(m, d)

    return {
        "BatchPlant.step (fixed input)": plant_step,
        "BatchPlant.live rows, step()": live_step,
        "rollout nstep=1": rollout1,
        "mj_step loop over B MjData": mj_over_b,
    }


def rollout_reference(B: int, T: int) -> Callable[[], None]:
    models = [load_model() for _ in range(B)]
    ctrl = np.zeros((B, T, 3))
    ctrl[:, :, 0] = 0.1 * np.sin(1.5 * np.arange(T) * 1e-3)
    x0 = fullphysics_from_x(np.zeros((B, 4)))
    out = np.empty((B, T, 5))
    data = [mujoco.MjData(models[0])]
    return lambda: mj_rollout.rollout(models, data, x0, ctrl, control_spec=CONTROL_SPEC,
                                      nstep=T, state=out)  # fmt: skip


def cold_warm() -> tuple[tuple[float, float], tuple[float, float]]:
    """Seconds (wall, CPU) to compile or load the kernel and run 10 steps, in a fresh
    process (numba imported, inputs built beforehand): with an empty numba cache, then
    with the cache it left."""
    env = dict(os.environ)
    here = str(Path(__file__).parent)
    env["PYTHONPATH"] = here + os.pathsep + env.get("PYTHONPATH", "")
    got = []
    with tempfile.TemporaryDirectory() as cache:
        env["NUMBA_CACHE_DIR"] = cache
        for _ in range(2):
            p = subprocess.run([sys.executable, "-c", COLD_SNIPPET], env=env,
                               capture_output=True, text=True, check=True)  # fmt: skip
            w, c = p.stdout.split()[-2:]
            got.append((float(w), float(c)))
    return got[0], got[1]


def measured(args: argparse.Namespace, n: int) -> tuple[list[tuple[str, int, float, float]],
                                                       float, dict[int, tuple[float, float]]]:
    """Rows (a)-(e) (name, B, wall, CPU per scenario-step), (a)'s CPU time and (c)'s per B;
    run with MuJoCo's timers off, as the engine runs."""
    rows: list[tuple[str, int, float, float]] = []
    w, c = timed(mj_loop(n))
    a_c = c / n
    rows.append(("(a)  bare mj_step Python loop", 1, w / n, a_c))
    kernel.compiled()
    ref_c: dict[int, tuple[float, float]] = {}
    for B in args.batches:
        T = int(round(args.duration / 1e-3))
        nb = max(200, 20000 // B)
        for name, fn in batch_steppers(B, nb).items():
            w, c = timed(fn)
            rows.append((f"(b)  {name}", B, w / (nb * B), c / (nb * B)))
        w, c = timed(rollout_reference(B, T))
        ref_c[B] = (w / (B * T), c / (B * T))
        rows.append(("(c)  rollout, precomputed controls, 1 thread", B, *ref_c[B]))
        inp = batch_inputs(B, args.duration)
        w, c = timed(lambda inp=inp: run_numpy(inp))
        rows.append((f"(d)  run_numpy, {args.duration:g} s c_fault_ftc_design", B,
                     w / (B * T), c / (B * T)))  # fmt: skip
        inp = batch_inputs(B, args.duration)
        w, c = timed(lambda inp=inp: kernel.run_kernel(inp))
        rows.append(("(e)  run_kernel", B, w / (B * T), c / (B * T)))
    return rows, a_c, ref_c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batches", type=int, nargs="+", default=[5, 64])
    ap.add_argument("--duration", type=float, default=5.0)
    args = ap.parse_args()
    print(f"machine: {os.cpu_count()} cores, load {os.getloadavg()[0]:.2f}; mujoco "
          f"{mujoco.__version__}, numpy {np.__version__}")  # fmt: skip
    n = 20000
    w, c = timed(mj_loop(n))
    on = ("(a0) bare mj_step Python loop, MuJoCo's timers on", 1, w / n, c / n)
    with timers_off():
        rows, a_c, ref_c = measured(args, n)
    print(f"\n{'':52s} {'B':>3s} {'wall us':>8s} {'cpu us':>7s} {'/(a)':>6s} {'/(c)':>6s}")
    for name, B, w, c in [on, *rows]:
        rc = ref_c.get(B, (float("nan"),) * 2)[1]
        print(f"{name:52s} {B:3d} {w * 1e6:8.2f} {c * 1e6:7.2f} {c / a_c:6.2f} {c / rc:6.2f}")
    print("ratios on CPU time; (c) is per batch size")
    (cw, cc), (ww, wc) = cold_warm()
    print(f"kernel start, fresh process (compile/load + 10 steps): cold (empty cache) "
          f"{cw:.1f} s wall / {cc:.1f} s CPU; warm (cached) {ww:.1f} s / {wc:.1f} s")  # fmt: skip


if __name__ == "__main__":
    main()
