"""The certificate sweep over control periods (``docs/sampled.md``).

Run: ``.venv/bin/python bench/bench_sampled.py [--periods 1,2,5,10,20]``. For each period
(ms) and an input delay of 0 and 1 period it prints the sampled-data certificate
(:func:`ftc.synthesis.sampled_certificate.certify_sampled`) of

* the continuous LMI design (``ftc design``) implemented at the period,
* the design made for the period (``ftc design --period``,
  :func:`ftc.synthesis.discrete_design.design_for_period`; designed without delay),
* the paper's printed gains (printed model, printed observer): spectral radius only,

then where explicit RK4 of the software states breaks (their fastest eigenvalue times
``Ts`` against RK4's stability region, :func:`ftc.synthesis.sampled.rk4_stable_step`) and the
first period (whole physics steps) at which each loop has an unstable frozen map.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from ftc.control.gains import Gains, paper_gains
from ftc.model.ts import TSModel, build_ts_model, printed_ts_model
from ftc.synthesis.design import design_gains
from ftc.synthesis.discrete_design import design_for_period
from ftc.synthesis.sampled import (
    Timing,
    build_sampled_loop,
    rk4_stable_step,
    software_matrix,
)
from ftc.synthesis.sampled_certificate import certify_sampled

DT = 1e-3


def rate(x: float | None) -> str:
    return "unstable/none" if x is None else f"{x:.4f}"


def software_eigs(ts: TSModel, g: Gains, observer: str) -> np.ndarray:
    """Eigenvalues of the software block (observer and q) at every vertex."""
    out = []
    for k in range(ts.n_vertices):
        F = g.G[k] if observer == "corrected" else ts.B[k]
        M = software_matrix(ts.A[k], g.N[k], F, g.Gamma @ g.Phi[k] @ g.C, g.sigma)
        out.append(np.linalg.eigvals(M[4:, 4:]))
    return np.concatenate(out)


def first_unstable(
    ts: TSModel, g: Gains, observer: str, max_steps: int = 60, software: str = "rk4"
) -> int | None:
    """Smallest N (physics steps) at which a frozen map has spectral radius >= 1."""
    for N in range(1, max_steps + 1):
        tm = Timing(N * DT, DT, software=software)
        loop = build_sampled_loop(ts, g, tm, observer, points=1)
        if loop.spectral_radius().max() >= 1:
            return N
    return None


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--periods", default="1,2,5,10,20", help="periods in ms")
    args = ap.parse_args()
    periods = [float(x) * 1e-3 for x in args.periods.split(",")]
    ts = build_ts_model()
    cont = design_gains(ts)
    pts, pg = printed_ts_model(), paper_gains()
    print("| period | delay | continuous design: rate [1/s] (spectral bound) | design for "
          "the period: rate (fault bandwidth) | printed gains: spectral radius |")
    print("|---|---|---|---|---|")
    designs: dict[float, tuple[Gains, float]] = {}
    for Ts in periods:
        t0 = time.perf_counter()
        gd, cd = design_for_period(ts, Ts, DT)
        designs[Ts] = (gd, time.perf_counter() - t0)
        for delay in (0.0, 1.0):
            tm = Timing(Ts, DT, input_delay=delay)
            cc = certify_sampled(ts, cont, tm)
            cdd = cd if delay == 0 else certify_sampled(ts, gd, tm)
            sp = build_sampled_loop(pts, pg, tm, "printed", points=1).spectral_radius().max()
            fb = gd.settings["period_design"]["fault_bandwidth"]
            print(f"| {Ts * 1e3:g} ms | {delay:g} | {rate(cc.decay_rate)} "
                  f"({cc.rate_bound:.4f}) | {rate(cdd.decay_rate)} ({fb:g} 1/s) | {sp:.6f} |")
    print()
    for Ts, (gd, wall) in designs.items():
        print(f"design for {Ts * 1e3:g} ms: {wall:.1f} s, K_P = {np.round(gd.KP[0, 0], 3)}, "
              f"K_I = {gd.KI[0, 0, 0]:.3f}, tried {gd.settings['period_design']['tried']}")
    print()
    for label, model, g, obs in (
        ("continuous design", ts, cont, "corrected"),
        ("printed gains", pts, pg, "printed"),
        ("design for 20 ms", ts, designs.get(0.02, (cont, 0))[0], "corrected"),
    ):
        eig = software_eigs(model, g, obs)
        fast = eig[np.argmax(np.abs(eig))]
        h = rk4_stable_step(eig)
        N = first_unstable(model, g, obs)
        Nx = first_unstable(model, g, obs, software="exact")
        print(f"{label}: fastest software eigenvalue {fast:.4g} 1/s; RK4 of the software "
              f"alone stable up to Ts = {h * 1e3:.2f} ms; first unstable loop at "
              f"{'none up to 60' if N is None else N} ms (software discretised exactly: "
              f"{'none up to 60' if Nx is None else Nx} ms)")


if __name__ == "__main__":
    main()
