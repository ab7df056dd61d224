"""Benchmark: cost of a run's Rerun recording (and mismatch statistics) vs the run itself.

A 60 s run at dt = 1 ms (60,000 rows) of the MuJoCo plant is generated open loop with a
seeded input and disturbance; its mismatch statistics are computed (against its own and
a +10 % link-mass design model, so every mismatch entity is present) and it is recorded
with :func:`ftc.io.recording.write_recording`, at full rate and as a viewing recording (every
10th row). The full-rate recording's wall time (best of ``--repeat``) is compared with

* stepping the MuJoCo plant 60,000 times in a plain Python loop
  (``data.ctrl[0] = u; mujoco.mj_step``), a lower bound on any run's wall time;
* with ``--engine``, a real closed-loop run of the simulation engine (``ftc.suite.batch``) on a
  60 s paper scenario, when that module is available.

Run: ``.venv/bin/python bench/bench_record.py [--steps N] [--repeat R] [--engine]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from ftc.io.recording import viewing_every, write_recording
from ftc.model.params import Params
from ftc.model.plant import load_model
from ftc.model.ts import PAPER_R
from ftc.sim.mismatch import mismatch_stats, plant_trajectory

DT = 1e-3
TARGET = 0.10


def best(fn, repeat: int) -> tuple[float, float]:
    """Best and median wall time [s] of ``repeat`` calls."""
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times), statistics.median(times)


def mujoco_loop(steps: int, u: np.ndarray) -> None:
    m = load_model()
    d = mujoco.MjData(m)
    uu = u.tolist()
    for k in range(steps):
        d.ctrl[0] = uu[k]
        mujoco.mj_step(m, d)


def engine_run() -> float | None:
    """Wall time of one 60 s closed-loop engine run, or None when unavailable."""
    try:
        from ftc.config.scenario import load_scenario
        from ftc.resources import VALIDATION_DIR
        from ftc.suite.batch import run_scenarios
        from ftc.suite.gains import resolve_gains
    except ImportError:
        return None
    path = VALIDATION_DIR / "paper" / "d_fault_ftc_paper_printed.toml"
    if not path.is_file():
        return None
    s = load_scenario(path)
    t0 = time.perf_counter()
    run_scenarios([s], resolve_gains([s]), record=True)
    return time.perf_counter() - t0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--steps", type=int, default=60_000)
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--engine", action="store_true", help="also time a real engine run")
    args = ap.parse_args()
    T = args.steps
    rng = np.random.default_rng(0)
    t = np.arange(T) * DT
    u = 0.5 * np.sin(1.5 * t) + 0.2 * rng.standard_normal(T)
    d = np.repeat(rng.standard_normal(-(-T // 10)), 10)[:T]

    t0 = time.perf_counter()
    traj = plant_trajectory(u, d, x0=np.array([0.1, 0.0, 0.2, 0.0]))
    t_traj = time.perf_counter() - t0
    loop_best, loop_med = best(lambda: mujoco_loop(T, u), args.repeat)

    design = Params().scaled({"m": 1.1})
    series: dict = {}

    def do_mismatch() -> None:
        series.update(mismatch_stats(traj, Params(), DT, PAPER_R, design_params=design)[0])

    mm_best, mm_med = best(do_mismatch, max(1, args.repeat // 2))

    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "bench.rrd"
        meta = {"scenario": "bench", "dt": DT, "params": Params(), "design_params": design,
                "events": [(10.0, "INFO", "fault onset"), (40.0, "INFO", "fault end")]}  # fmt: skip
        rec_best, rec_med = best(lambda: write_recording(out, traj, meta, series), args.repeat)
        size = os.path.getsize(out)
        every = viewing_every(DT)
        view_best, view_med = best(
            lambda: write_recording(out, traj, meta, series, every=every), args.repeat
        )
        view_size = os.path.getsize(out)

    n_series = len(series) + sum(1 for _ in traj) - 1
    print(f"rows: {T} (dt = {DT} s, {T * DT:.0f} s run), {n_series} scalar series + 2 poses")
    print(f"MuJoCo plain loop (ctrl + mj_step): best {loop_best * 1e3:8.1f} ms, "
          f"median {loop_med * 1e3:8.1f} ms ({loop_best / T * 1e6:.2f} us/step)")  # fmt: skip
    print(f"open-loop plant trajectory (+ qfrc, increments, state copy): {t_traj * 1e3:8.1f} ms")
    print(f"mismatch_stats (plant + design model): best {mm_best * 1e3:8.1f} ms, "
          f"median {mm_med * 1e3:8.1f} ms")  # fmt: skip
    print(f"write_recording, full rate: best {rec_best * 1e3:8.1f} ms, median "
          f"{rec_med * 1e3:8.1f} ms, {size / 1e6:.1f} MB")  # fmt: skip
    print(f"write_recording, viewing (every {every}th row): best {view_best * 1e3:8.1f} ms, "
          f"median {view_med * 1e3:8.1f} ms, {view_size / 1e6:.1f} MB")  # fmt: skip
    ratio = rec_best / loop_best
    print(f"recording / MuJoCo plain loop = {ratio:.1%} (target < {TARGET:.0%}: "
          f"{'met' if ratio < TARGET else 'NOT met'})")  # fmt: skip
    print(f"mismatch  / MuJoCo plain loop = {mm_best / loop_best:.1%}")
    if args.engine:
        eng = engine_run()
        if eng is None:
            print("engine: not available")
        else:
            print(f"engine run (60 s, paper scenario d): {eng:.2f} s; recording / engine run = "
                  f"{rec_best / eng:.1%} (target < {TARGET:.0%}: "
                  f"{'met' if rec_best / eng < TARGET else 'NOT met'}); "
                  f"mismatch / engine run = {mm_best / eng:.1%}")  # fmt: skip


if __name__ == "__main__":
    main()
