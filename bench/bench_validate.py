"""Benchmark: wall time of the default suite (`ftc validate`, 5 runs x 60 s at 1 ms).

Target: under 30 s on this machine. Prints the wall time of each phase measured
in one run, and the engine's cost per scenario-step beside MuJoCo's own ``mj_step`` loop,
as a ratio (the machines are shared and noisy: compare ratios, not seconds).

    .venv/bin/python bench/bench_validate.py
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import mujoco
import numpy as np

from ftc.io.figures import paper_figures
from ftc.io.recording import write_recording
from ftc.io.report import write_trajectory
from ftc.model.plant import load_model
from ftc.suite.gains import resolve_gains
from ftc.suite.outputs import recording_meta
from ftc.suite.validate import collect_scenarios, run_suite


def main() -> None:
    t0 = time.perf_counter()
    scenarios = collect_scenarios([])
    gains = resolve_gains(scenarios)  # includes the LMI design of run c
    t1 = time.perf_counter()
    results, series, summaries = run_suite(scenarios, gains)
    t2 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)
        for r, ser, summ in zip(results, series, summaries, strict=True):
            write_trajectory(out / f"{r.scenario.name}.parquet", r.trajectory)
            write_recording(
                out / f"{r.scenario.name}.rrd", r.trajectory, recording_meta(r, summ), ser
            )
        t3 = time.perf_counter()
        paper_figures({r.scenario.name: r.trajectory for r in results}, out)
        t4 = time.perf_counter()

    steps = sum(s.steps for s in scenarios)
    m = load_model()
    d = mujoco.MjData(m)
    n = 20000
    ts = time.perf_counter()
    for k in range(n):
        d.ctrl[0] = 0.1 * np.sin(1.5 * k * 1e-3)
        mujoco.mj_step(m, d)
    mj = (time.perf_counter() - ts) / n

    total = t4 - t0
    print(f"scenarios + design      {t1 - t0:7.2f} s")
    print(f"simulation + mismatch   {t2 - t1:7.2f} s  ({steps} scenario-steps)")
    print(f"tables + recordings     {t3 - t2:7.2f} s")
    print(f"figures                 {t4 - t3:7.2f} s")
    print(f"total                   {total:7.2f} s  (target < 30 s: {total < 30})")
    per = (t2 - t1) / steps
    print(
        f"engine per scenario-step {per * 1e6:6.1f} us; bare mj_step loop {mj * 1e6:.1f} us; "
        f"ratio {per / mj:.1f}"
    )


if __name__ == "__main__":
    main()
