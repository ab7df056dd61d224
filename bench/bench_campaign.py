"""Benchmark: robustness campaigns, three quantities measured in one run on this machine.

(a) Throughput. A campaign with every feature of the closed loop on (reference model,
    observer, PID-FTTC with the D term, the paper's fault, Gaussian disturbance,
    measurement noise, a voltage limit, online metrics; recording off): 256 runs (the
    shipped robustness campaign's 128 samples x 2 gains sets, +-20 % on every parameter)
    of ``--duration-a`` seconds at 1 ms on ``--workers`` processes, in batches of the
    shipped campaign's ``batch_size`` (64; ``--batch-a``). Its throughput in
    scenario-steps per second (simulation phase, wall clock: task transfer, result writing
    and what is left of the pool's start-up, which begins in the background during the
    gains phase, included) is compared with MuJoCo's own ``rollout`` of the same
    compiled plants with precomputed controls (the nominal input plus the fault as ctrl,
    the disturbance torques as qfrc_applied), ``nstep`` = the whole run, the same RK4
    integrator and the same cores (``Rollout(nthread=workers)``). The engine steps MuJoCo
    with its profiler timers off (:func:`ftc.model.timers.timers_off`), so the target is
    judged against ``rollout`` with them off too (like for like): ratio >= 0.85; the ratio
    to ``rollout`` as a Python user runs it by default (timers on) is printed beside it.
    All are measured ``--repeat-a`` times, alternating, and the best of each compared
    (other processes on a shared machine only ever slow a measurement down).
(b) The shipped campaign ``validation/campaigns/robustness.toml`` (384 runs of 60 s at
    1 ms) end to end through the ``ftc campaign`` command (a subprocess: start-up, the
    gains design, the simulation, table, summary, plots and the worst cases re-run with
    recordings). Target: under 5 minutes.
(c) Memory: peak resident memory of the client and of the largest worker process for a
    campaign of N runs and one of 4N runs (10 s each, batches of 32), each in a fresh
    process. Flat means the 4N numbers equal the N numbers up to noise.

Run: ``.venv/bin/python bench/bench_campaign.py [--workers 2] [--duration-a 20] [--repeat-a 2]
[--skip-b] [--memory-n 128]``.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import subprocess
import sys
import tempfile
import time
import tomllib
from contextlib import nullcontext
from pathlib import Path

import mujoco
import numpy as np
from mujoco import rollout as mj_rollout

from ftc.campaign.run import run_campaign
from ftc.config.campaign import Campaign, parse_campaign
from ftc.model.plant import CONTROL_SPEC, PlantSettings, fullphysics_from_x, load_model
from ftc.model.timers import timers_off
from ftc.model.ts import PAPER_R
from ftc.resources import VALIDATION_DIR
from ftc.sim.actuator import fault_arrays
from ftc.sim.signals import DisturbanceStream, streams

ROBUSTNESS = VALIDATION_DIR / "campaigns" / "robustness.toml"
SHIPPED = tomllib.loads(ROBUSTNESS.read_text())
FTC = Path(sys.executable).with_name("ftc")


def _scale_starts(families: list[dict], factor: float) -> None:
    """Scale the fault families' start times (numbers or distribution bounds) in place."""
    for fam in families:
        for fault in fam.get("fault", []):
            start = fault.get("start")
            if isinstance(start, int | float):
                fault["start"] = start * factor
            elif isinstance(start, dict):
                for key in ("low", "high", "value", "mean"):
                    if key in start:
                        start[key] = start[key] * factor


def campaign(duration: float, samples: int, batch: int, features: bool) -> Campaign:
    """The shipped robustness campaign, shortened, optionally with noise and saturation.

    Shorter than the shipped runs (60 s), the fault families' start times shrink in
    proportion, so that every fault starts inside the run (the campaign refuses a fault
    that starts after the run's end)."""
    data = copy.deepcopy(SHIPPED)
    data.update(samples=samples, batch_size=batch, name=f"bench_{samples}x{duration:g}s")
    base = tomllib.loads((ROBUSTNESS.parent / data["base"]).read_text())
    if duration < base["duration"]:
        _scale_starts(data["fault_family"], duration / base["duration"])
    override = {"duration": duration, "metrics": {"window_start": min(10.0, duration / 3)}}
    if features:
        override |= {"noise": {"std": 1e-4}, "actuator": {"voltage_limit": 5.0}}
    data["override"] = override
    return parse_campaign(data, str(ROBUSTNESS))


def rollout_baseline(camp: Campaign, nthread: int) -> tuple[float, float, int]:
    """Wall times of MuJoCo's rollout of the campaign's plants over the whole run with
    precomputed controls, MuJoCo's profiler timers off and then on (the same plants and
    controls), and the number of scenario-steps."""
    scen = [camp.scenario(u) for u in range(camp.n_units)]
    T, dt = scen[0].steps, scen[0].dt
    t = np.arange(T) * dt
    models = [load_model(s.params, PlantSettings(s.integrator, s.dt)) for s in scen]
    ctrl = np.zeros((len(scen), T, 3))
    act = fault_arrays([list(s.faults) for s in scen], t, np.full(len(scen), np.inf))
    R = PAPER_R[:, 0]
    for b, s in enumerate(scen):
        d = DisturbanceStream(s.disturbance, dt, T, streams(s.seed)[0]).window(0, T)[:, 0]
        ctrl[b, :, 0] = s.input.evaluate(t) + act.add[b]
        ctrl[b, :, 1] = R[1] * d * s.params.Jm
        ctrl[b, :, 2] = R[3] * d * s.params.Jl
    x0 = fullphysics_from_x(np.zeros((len(scen), 4)))
    datas = [mujoco.MjData(models[0]) for _ in range(nthread)]
    out = np.empty((len(scen), T, x0.shape[1]))
    walls = []
    with mj_rollout.Rollout(nthread=nthread) as r:
        for timers in (False, True):
            with nullcontext() if timers else timers_off():
                t0 = time.perf_counter()
                r.rollout(models, datas, x0, ctrl, control_spec=CONTROL_SPEC, nstep=T,
                          state=out)  # fmt: skip
                walls.append(time.perf_counter() - t0)
            assert np.isfinite(out).all()
    return walls[0], walls[1], len(scen) * T


def part_a(args: argparse.Namespace, tmp: Path) -> None:
    camp = campaign(args.duration_a, 128, args.batch_a, features=True)
    print(
        f"(a) closed loop: {camp.n_units} runs x {args.duration_a:g} s, all features on, "
        f"batches of {camp.batch_size}, {args.workers} worker processes; MuJoCo rollout of "
        f"the same plants, precomputed controls, nstep = whole run, "
        f"Rollout(nthread={args.workers}); {args.repeat_a} rounds, alternating"
    )
    cls, bases, defaults = [], [], []
    for r in range(args.repeat_a):
        res = run_campaign(camp, tmp / f"a{r}", workers=args.workers, recordings=False,
                           plots=False, stream=open(os.devnull, "w"))  # fmt: skip
        cls.append(res.steps / res.phases["simulate"])
        wall, wall_on, steps = rollout_baseline(camp, args.workers)
        bases.append(steps / wall)
        defaults.append(steps / wall_on)
        print(
            f"    round {r + 1}: closed loop {cls[-1]:,.0f} scenario-steps/s "
            f"({args.workers / cls[-1] * 1e6:.2f} us per scenario-step per core; simulation "
            f"phase {res.phases['simulate']:.1f} s incl. pool start-up), rollout "
            f"{bases[-1]:,.0f} scenario-steps/s ({wall:.1f} s): ratio {cls[-1] / bases[-1]:.2f}; "
            f"rollout with MuJoCo's timers on {defaults[-1]:,.0f} ({wall_on:.1f} s): ratio "
            f"{cls[-1] / defaults[-1]:.2f}"
        )
    ratio = max(cls) / max(bases)
    print(
        f"    best closed loop / best rollout = {ratio:.2f} (target >= 0.85: "
        f"{'met' if ratio >= 0.85 else 'NOT met'}); per round: "
        + ", ".join(f"{c / b:.2f}" for c, b in zip(cls, bases, strict=True))
        + f"; against rollout with MuJoCo's timers on: {max(cls) / max(defaults):.2f}"
    )


def part_b(args: argparse.Namespace, tmp: Path) -> None:
    out = tmp / "b"
    cmd = [str(FTC), "campaign", str(ROBUSTNESS), "--out", str(out), "--workers", str(args.workers)]
    name = f"validation/campaigns/{ROBUSTNESS.name}"
    print(f"(b) ftc campaign {name} (256 runs x 60 s at 1 ms), end to end")
    t0 = time.perf_counter()
    p = subprocess.run(cmd, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if p.returncode not in (0, 1):
        print(p.stdout, p.stderr)
        raise SystemExit("(b) failed")
    s = json.loads((out / "summary.json").read_text())
    phases = ", ".join(f"{k} {v:.1f} s" for k, v in s["phases_s"].items())
    print(
        f"    wall time {wall:.1f} s = {wall / 60:.2f} min (target < 5 min: "
        f"{'met' if wall < 300 else 'NOT met'}); phases: {phases}"
    )
    for label, pr in s["pass_rate"].items():
        print(f"    {label}: {pr['passed']}/{pr['runs']} passed, {pr['diverged']} diverged")


MEMORY_SNIPPET = """
import json, sys, os
sys.path.insert(0, {bench!r})
from bench_campaign import campaign
from ftc.campaign.executors import peak_rss_mb
from ftc.campaign.run import run_campaign
camp = campaign(10.0, {samples}, 32, features=True)
res = run_campaign(camp, {out!r}, workers={workers}, recordings=False, plots=False,
                   stream=open(os.devnull, "w"))
print(json.dumps({{"units": camp.n_units, "client_mb": peak_rss_mb(),
    "worker_mb": res.worker_rss_mb,
    "simulate_s": res.phases["simulate"]}}))
"""


def part_c(args: argparse.Namespace, tmp: Path) -> None:
    n = args.memory_n
    print(f"(c) peak memory, {n} vs {4 * n} runs of 10 s (batches of 32), each in a fresh process")
    got = []
    for samples in (n // 2, 2 * n):
        code = MEMORY_SNIPPET.format(
            bench=str(Path(__file__).parent),
            samples=samples,
            out=str(tmp / f"c{samples}"),
            workers=args.workers,
        )
        p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
        if p.returncode:
            print(p.stderr)
            raise SystemExit("(c) failed")
        r = json.loads(p.stdout.strip().splitlines()[-1])
        got.append(r)
        print(
            f"    {r['units']:5d} runs: client {r['client_mb']:.0f} MiB, largest worker "
            f"{r['worker_mb']:.0f} MiB ({r['simulate_s']:.1f} s)"
        )
    a, b = got
    print(
        f"    {4 * n} / {n} runs: client x{b['client_mb'] / a['client_mb']:.2f}, "
        f"worker x{b['worker_mb'] / a['worker_mb']:.2f} (flat: about x1.00)"
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    ap.add_argument("--duration-a", type=float, default=20.0)
    ap.add_argument("--batch-a", type=int, default=SHIPPED["batch_size"])
    ap.add_argument("--repeat-a", type=int, default=2)
    ap.add_argument("--skip-b", action="store_true")
    ap.add_argument("--memory-n", type=int, default=128)
    args = ap.parse_args()
    print(
        f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f} at start; "
        f"mujoco {mujoco.__version__}, numpy {np.__version__}"
    )
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        part_a(args, tmp)
        if not args.skip_b:
            part_b(args, tmp)
        part_c(args, tmp)
    print(f"load average {os.getloadavg()[0]:.2f} at the end (other processes share the cores)")


if __name__ == "__main__":
    main()
