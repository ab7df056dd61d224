"""Benchmark: the paper's fault scenario at control periods of 1, 2, 5, 10 and 20 ms.

For the certified design (``validation/paper/c_fault_ftc_design.toml``) and the printed
gains (``validation/paper/d_fault_ftc_paper_printed.toml``), both discretisations of the
software states (``rk4``, the default, and ``exact``), it prints the tracking RMS and peak
of the link angle over t > 10 s, the fault-estimate RMS, whether the run diverged, and the
wall time of each batch (the controller runs at 1/N of the physics steps); then the same
with an input delay of 1 to 20 ms at a 1 ms period. Then the
stability limit of explicit RK4 on the software states' own dynamics: the largest period
``h`` with ``|R(h lambda)| <= 1`` for every eigenvalue ``lambda`` of
:func:`ftc.control.laws.software_matrix` at each vertex, ``R(z) = 1 + z + z^2/2 + z^3/6 +
z^4/24``. The table is the one in ``docs/timing.md``.

    .venv/bin/python bench/bench_period.py [--duration 60]
"""

from __future__ import annotations

import argparse
import dataclasses
import time

import numpy as np

from ftc.config.scenario import Scenario, load_scenario
from ftc.control.laws import LoopMatrices, software_matrix
from ftc.resources import VALIDATION_DIR
from ftc.suite.batch import design_model, run_scenarios
from ftc.suite.gains import resolve_gains

PERIODS = (0.001, 0.002, 0.005, 0.01, 0.02)
#: Input delays [s] at a 1 ms period.
DELAYS = (0.001, 0.002, 0.005, 0.01, 0.02)
FILES = {"design": "c_fault_ftc_design.toml", "printed": "d_fault_ftc_paper_printed.toml"}


def rk4_factor(z: np.ndarray) -> np.ndarray:
    """The RK4 stability function R(z) = 1 + z + z^2/2 + z^3/6 + z^4/24."""
    return 1 + z + z**2 / 2 + z**3 / 6 + z**4 / 24


def rk4_limit(eigs: np.ndarray, h_hi: float = 1.0) -> float:
    """The largest h in (0, h_hi] with |R(h lambda)| <= 1 for all eigenvalues with a
    negative real part (a scan, then bisection on the first crossing)."""
    eigs = eigs[eigs.real < 0]
    hs = np.linspace(h_hi / 4000, h_hi, 4000)
    ok = np.array([np.all(np.abs(rk4_factor(h * eigs)) <= 1.0) for h in hs])
    if ok.all():
        return h_hi
    i = int(np.argmin(ok))
    lo, hi = (hs[i - 1] if i else 0.0), hs[i]
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.all(np.abs(rk4_factor(mid * eigs)) <= 1.0) else (lo, mid)
    return lo


def software_eigenvalues(s: Scenario, gains: object) -> list[np.ndarray]:
    """Eigenvalues of the software state's matrix ``[x_r; z; q]`` at each vertex."""
    model = design_model(s, gains)  # type: ignore[arg-type]
    mats = LoopMatrices.stack([model], [gains], [s.controller.observer])  # type: ignore[list-item]
    n, p = mats.C.shape[1], mats.B_all.shape[-1]
    out = []
    for i in range(model.n_vertices):
        mu = np.zeros((1, model.n_vertices))
        mu[0, i] = 1.0
        bl = mats.blend(mu)
        GPhiC = bl.GPhi @ mats.C
        M = np.zeros((1, 2 * n + p, 2 * n + p))
        software_matrix(bl.M, bl.Cin[:, n:, -p:], GPhiC, mats.sigma, out=M)
        out.append(np.linalg.eigvals(M[0]))
    return out


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    args = ap.parse_args()
    base = {k: load_scenario(VALIDATION_DIR / "paper" / f) for k, f in FILES.items()}
    base = {k: dataclasses.replace(s, duration=args.duration, criteria=()) for k, s in base.items()}
    gains = dict(zip(base, resolve_gains(list(base.values())), strict=True))
    print("| gains | period [ms] | discretisation | track RMS theta_l [rad] | track peak "
          "theta_l [rad] | fault-est RMS [V] | diverged | wall [s] |")  # fmt: skip
    print("|---|---|---|---|---|---|---|---|")
    wall1 = {}
    for disc in ("rk4", "exact"):
        for period in PERIODS:
            runs = [
                dataclasses.replace(
                    s, name=f"{k}_{period}", controller=dataclasses.replace(
                        s.controller, period=period, discretisation=disc))
                for k, s in base.items()
            ]  # fmt: skip
            t0 = time.perf_counter()
            res = run_scenarios(runs, [gains[k] for k in base], record=False)
            wall = time.perf_counter() - t0
            wall1.setdefault(disc, wall)
            for k, r in zip(base, res, strict=True):
                m = r.metrics
                div = "no" if np.isnan(r.diverged_at) else f"at {r.diverged_at:.3f} s"
                print(f"| {k} | {period * 1e3:g} | {disc} | {m['track_rms.theta_l']:.3e} | "
                      f"{m['track_max.theta_l']:.3e} | {m['fault_est_rms']:.3e} | {div} | "
                      f"{wall:.1f} (x{wall1[disc] / wall:.1f}) |")  # fmt: skip
    print()
    print("| gains | input delay [ms] | track RMS theta_l [rad] | track peak theta_l [rad] | "
          "fault-est RMS [V] | diverged |")  # fmt: skip
    print("|---|---|---|---|---|---|")
    for delay in DELAYS:
        runs = [
            dataclasses.replace(
                s, name=f"{k}_d{delay}", controller=dataclasses.replace(
                    s.controller, input_delay=round(delay / s.dt)))
            for k, s in base.items()
        ]  # fmt: skip
        for k, r in zip(base, run_scenarios(runs, [gains[k] for k in base], record=False),
                        strict=True):  # fmt: skip
            m = r.metrics
            div = "no" if np.isnan(r.diverged_at) else f"at {r.diverged_at:.3f} s"
            print(f"| {k} | {delay * 1e3:g} | {m['track_rms.theta_l']:.3e} | "
                  f"{m['track_max.theta_l']:.3e} | {m['fault_est_rms']:.3e} | {div} |")
    print()
    print("| gains | vertex | fastest eigenvalue of [x_r; z; q] | abs [1/s] | RK4 limit h [ms] |")
    print("|---|---|---|---|---|")
    for k, s in base.items():
        for i, ev in enumerate(software_eigenvalues(s, gains[k])):
            fast = ev[np.argmax(np.abs(ev))]
            print(f"| {k} | {i + 1} | {fast.real:.4g}{fast.imag:+.4g}j | {abs(fast):.4g} | "
                  f"{rk4_limit(ev) * 1e3:.3f} |")  # fmt: skip


if __name__ == "__main__":
    main()
