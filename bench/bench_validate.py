"""Benchmark: time of the default suite (`ftc validate`, 5 runs x 60 s at 1 ms) by phase.

Target: under 30 s on this machine. Prints the wall and CPU time of each phase measured in
one run, the share of the model-mismatch statistics in the simulation (the engine run
plus the statistics, target at most 10 %), and the engine's cost per scenario-step beside
MuJoCo's own ``mj_step`` loop, as a ratio (target at most 2), and the whole suite's CPU
time (the first mismatch pass, not the second) against the bare stepping of its five
runs (target at most 3). The machines are shared and noisy: compare ratios, and CPU
time rather than wall time, not seconds.

The engine steps MuJoCo with its profiler timers off (:func:`ftc.model.timers.timers_off`),
so the bare loop the targets are judged against runs with them off too (like for like);
the bare loop as a Python user runs it by default (timers on) is printed beside it.

The statistics (:func:`ftc.suite.validate.run_mismatch`) are timed on their own after the
engine run (:func:`ftc.suite.batch.run_scenarios`), twice: the first pass includes loading
(or, with an empty cache, compiling) the compiled kernels of :mod:`ftc.sim.compiled`, the
second is the steady cost.

The outputs are written as ``ftc validate`` writes them
(:func:`ftc.suite.outputs.write_validation`): each run's table and viewing recording by
:func:`ftc.suite.outputs.write_run_files`, then figures, ``report.html``, ``report.json``
and ``junit.xml``. ``--full-rate-recordings`` records every row instead (as
``ftc validate --full-rate-recordings`` does).

    .venv/bin/python bench/bench_validate.py [--full-rate-recordings]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import mujoco
import numpy as np

from ftc.io.figures import paper_figures
from ftc.io.html import write_validation_html
from ftc.io.report import write_junit, write_report
from ftc.model.plant import load_model
from ftc.model.timers import timers_off
from ftc.suite.batch import run_scenarios
from ftc.suite.gains import resolve_gains
from ftc.suite.outputs import report_header, write_run_files
from ftc.suite.validate import collect_scenarios, judge, run_mismatch

T = TypeVar("T")


def timed(fn: Callable[[], T]) -> tuple[T, float, float]:
    """``fn()`` with its wall and CPU time [s] (CPU: this process, all threads)."""
    w, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - w, time.process_time() - c


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--full-rate-recordings", action="store_true",
                    help="record every row (ftc validate --full-rate-recordings)")  # fmt: skip
    full_rate = ap.parse_args().full_rate_recordings
    phases: list[tuple[str, float, float]] = []

    def phase(name: str, fn: Callable[[], T]) -> T:
        out, wall, cpu = timed(fn)
        phases.append((name, wall, cpu))
        return out

    scenarios = phase("scenarios + design", lambda: collect_scenarios([]))
    gains = phase("gains (LMI design of run c)", lambda: resolve_gains(scenarios))
    results = phase("simulation (engine)", lambda: run_scenarios(scenarios, gains, record=True))
    mism = phase("mismatch, first pass", lambda: [run_mismatch(r) for r in results])
    phase("mismatch, second pass", lambda: [run_mismatch(r) for r in results])
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp)

        runs = judge(results)

        def write() -> None:
            for r, entry, (ser, summ) in zip(results, runs, mism, strict=True):
                entry["mismatch"] = summ
                entry["files"] = write_run_files(
                    r, ser, summ, out, r.scenario.name, full_rate=full_rate
                )

        phase("tables + recordings", write)
        trajs = {r.scenario.name: r.recorded_trajectory() for r in results}
        figs = phase("figures", lambda: paper_figures(trajs, out))

        def report() -> None:
            rep = {**report_header(time.perf_counter()), "passed": True,
                   "figures": [f.name for f in figs], "runs": runs}  # fmt: skip
            write_validation_html(out, rep)
            write_report(out / "report.json", rep)
            write_junit(out / "junit.xml", runs)

        phase("report.html, .json, junit", report)

    steps = sum(s.steps for s in scenarios)
    m = load_model()
    d = mujoco.MjData(m)
    n = 20000

    def bare() -> None:
        for k in range(n):
            d.ctrl[0] = 0.1 * np.sin(1.5 * k * 1e-3)
            mujoco.mj_step(m, d)

    _, _, on_cpu = timed(bare)  # MuJoCo as imported: its timers on

    def bare_off() -> None:
        with timers_off():
            bare()

    _, mj_wall, mj_cpu = timed(bare_off)

    t = {name: (wall, cpu) for name, wall, cpu in phases}
    for name, wall, cpu in phases:
        print(f"{name:30s} {wall:7.2f} s wall {cpu:7.2f} s CPU")
    total = [sum(p[i] for p in phases if p[0] != "mismatch, second pass") for i in (1, 2)]
    print(f"{'total':30s} {total[0]:7.2f} s wall {total[1]:7.2f} s CPU "
          f"(target < 30 s: {total[0] < 30})")  # fmt: skip
    sim = t["simulation (engine)"][1]
    for which in ("first", "second"):
        mm = t[f"mismatch, {which} pass"][1]
        print(f"mismatch share of engine + mismatch ({which} pass): {mm / (sim + mm):6.1%} CPU")
    per = sim / steps
    bare_step = mj_cpu / n
    print(
        f"engine per scenario-step {per * 1e6:6.1f} us CPU; bare mj_step loop "
        f"{bare_step * 1e6:.1f} us CPU; ratio {per / bare_step:.2f} (target <= 2: "
        f"{'met' if per / bare_step <= 2 else 'NOT met'}; both with MuJoCo's timers off; "
        f"the bare loop with them on {on_cpu / n * 1e6:.1f} us CPU, ratio "
        f"{per / (on_cpu / n):.2f})"
    )
    suite = total[1] / (steps * bare_step)
    print(
        f"whole suite {total[1]:.2f} s CPU / bare stepping of its {len(scenarios)} runs "
        f"({steps} steps, {steps * bare_step:.2f} s CPU) = {suite:.2f} (target <= 3: "
        f"{'met' if suite <= 3 else 'NOT met'})"
    )


if __name__ == "__main__":
    main()
