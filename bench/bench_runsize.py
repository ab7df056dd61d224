"""Measure the engine's cost per physics step, for the run-size estimate's constants.

Times :func:`ftc.sim.engine.run_batch` (the engine path: the compiled kernel for these
batches) on the default suite shortened to 5 s, one run and all five, with the
controller at every step and with a control period of 10 steps, best of 5 (wall and CPU
time). ``ftc/sim/runsize.py`` explains how the figures became its constants
(``STEP_SECONDS``, ``STEP_SECONDS_PER_RUN``, ``CONTROL_SECONDS_PER_RUN``). About 15 s
(the kernel compiled or loaded once, one LMI design).

    nice -n 19 .venv/bin/python bench/bench_runsize.py
"""

from __future__ import annotations

import time

from ftc.config.scenario import Scenario, parse_scenario
from ftc.control.gains import Gains
from ftc.files.reading import read_toml
from ftc.resources import VALIDATION_DIR
from ftc.sim.engine import engine_path, run_batch
from ftc.suite.batch import prepare
from ftc.suite.gains import resolve_gains

DURATION = 5.0
REPEAT = 5


def suite(period: float | None = None) -> list[Scenario]:
    """The default suite's scenarios, DURATION long (criteria dropped)."""
    out = []
    for path in sorted((VALIDATION_DIR / "paper").glob("*.toml")):
        data = read_toml(path)
        data["duration"] = DURATION
        data.setdefault("metrics", {})["window_start"] = 1.0
        data.pop("criteria", None)
        if period is not None:
            data.setdefault("controller", {})["period"] = period
        out.append(parse_scenario(data, source=str(path)))
    return out


def best(scenarios: list[Scenario], gains: list[Gains]) -> tuple[float, float, str]:
    """Best wall and CPU time [s] of REPEAT engine calls, and the engine path."""
    wall = cpu = float("inf")
    path = ""
    for _ in range(REPEAT):
        inp, _, _ = prepare(scenarios, gains)
        path = engine_path(inp)
        t0, c0 = time.perf_counter(), time.process_time()
        run_batch(inp, record=False)
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu, path


def main() -> None:
    base = suite()
    gains = resolve_gains(base)
    inp, _, _ = prepare(base, gains)
    run_batch(inp, record=False)  # compile or load the kernel
    steps = base[0].steps
    for period, label in ((None, "controller every step"), (0.01, "period 10 steps")):
        scen = suite(period)
        for n in (1, len(scen)):
            wall, cpu, path = best(scen[:n], gains[:n])
            print(
                f"{label}, B = {n} ({path}): wall {wall / steps * 1e6:.1f} us, "
                f"CPU {cpu / steps * 1e6:.1f} us per physics step"
            )


if __name__ == "__main__":
    main()
