"""Benchmark: the compiled loop's two steppers against MuJoCo's ``rollout``, in ONE process,
interleaved (steadier on a shared machine than the pool of ``bench_campaign.py`` part (a)).

The first batch of ``bench_campaign.py`` part (a) (the shipped robustness campaign, noise,
a voltage limit, the limit-aware law, two gains sets; ``--batch`` runs of ``--duration``
seconds) runs through :func:`ftc.sim.kernel.run_kernel` with ``stepper="window"`` (MuJoCo
called from the compiled loop, run after run) and ``stepper="batch"`` (``mujoco.batch``
step after step), and ``rollout`` steps the same plants with precomputed controls (one
thread; MuJoCo's profiler timers off, as the engine runs it:
:func:`ftc.model.timers.timers_off`), ``--repeat`` times in turn. Prints microseconds per
scenario-step (wall), the min and the median of each, and the ratios rollout / closed
loop (target of the engine-speed work: >= 0.85).

    .venv/bin/python bench/bench_stepper.py [--duration 8] [--batch 128] [--repeat 5]
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

sys.path.insert(0, str(Path(__file__).parent))
from bench_campaign import campaign

from ftc.campaign.run import make_task, resolve_gain_sets
from ftc.model.plant import CONTROL_SPEC, PlantSettings, fullphysics_from_x, load_model
from ftc.model.timers import timers_off
from ftc.sim import kernel
from ftc.suite.batch import prepare


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--duration", type=float, default=8.0)
    ap.add_argument("--batch", type=int, default=128)
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    camp = campaign(45.0, max(1, args.batch // 2), args.batch, features=True)
    task = make_task(camp, 0, resolve_gain_sets(camp))
    scen = [replace(s, duration=args.duration) for s in task.scenarios]
    inp_gains = list(task.gains)
    B, T = len(scen), scen[0].steps
    models = [load_model(s.params, PlantSettings(s.integrator, s.dt)) for s in scen]
    ctrl = np.zeros((B, T, 3))
    ctrl[:, :, 0] = 0.1 * np.sin(np.arange(T) * scen[0].dt)[None]
    x0 = fullphysics_from_x(np.zeros((B, 4)))
    out = np.empty((B, T, 5))
    roller = mj_rollout.Rollout(nthread=1)
    datas = [mujoco.MjData(models[0])]

    def closed(stepper: str) -> float:
        inp = prepare(scen, inp_gains)[0]
        t0 = time.perf_counter()
        kernel.run_kernel(inp, stepper=stepper)
        return time.perf_counter() - t0

    def rollout() -> float:
        with timers_off():  # as the engine steps MuJoCo: like for like
            t0 = time.perf_counter()
            roller.rollout(models, datas, x0, ctrl, control_spec=CONTROL_SPEC, nstep=T,
                           state=out)  # fmt: skip
            return time.perf_counter() - t0

    runs = {"window": lambda: closed("window"), "batch": lambda: closed("batch"),
            "rollout": rollout}  # fmt: skip
    for fn in runs.values():  # compile or load the loops, warm the caches
        fn()
    got: dict[str, list[float]] = {k: [] for k in runs}
    for _ in range(args.repeat):
        for name, fn in runs.items():
            got[name].append(fn() / (B * T) * 1e6)
    print(f"{B} runs x {args.duration:g} s, {args.repeat} interleaved repetitions "
          "(us per scenario-step, wall)")  # fmt: skip
    for name, v in got.items():
        print(f"  {name:8s} min {min(v):6.2f}  median {np.median(v):6.2f}")
    for name in ("window", "batch"):
        r = [a / b for a, b in zip(got["rollout"], got[name], strict=True)]
        print(
            f"  rollout / {name}: min-based {min(got['rollout']) / min(got[name]):.2f}, "
            f"per repetition median {np.median(r):.2f} (target >= 0.85)"
        )


if __name__ == "__main__":
    main()
