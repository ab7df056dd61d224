"""Wall time of the robust certificate and the robust design over a parameter box (target:
under 30 s each).

Run: ``.venv/bin/python bench/bench_robust.py [--box validation/boxes/all_20pct.toml]
[--outputs full,partial] [--polytope box,hull] [--no-design]``. A script, not a timed test.
For each case it prints the vertex count (polytope points times membership vertices), the
number of distinct vertices the LMIs are solved on, the certified decay rate, the
frozen-vertex bound, the L2-gain bounds (including those of the equivalent fault's remainder
``r_f``, :func:`ftc.synthesis.robust.l2_gain_output`; and, for comparison, the fixed-P bounds of
:func:`ftc.synthesis.robust.l2_gain_fixed_p` with the decay certificate's P), the wall time
and the process CPU time against the target (the machine is shared: CPU time is the
load-independent measure), for the nominal design's certificate
(:func:`ftc.synthesis.robust.certify_box`) and then for the robust design
(:func:`ftc.synthesis.robust_design.design_box`, hull polytope, target 0.3 1/s).
"""

from __future__ import annotations

import argparse
import time

t0 = time.perf_counter()
import cvxpy  # noqa: E402,F401

T_IMPORT = time.perf_counter() - t0

from ftc.config.box import load_box  # noqa: E402
from ftc.model.params import Params  # noqa: E402
from ftc.model.ts import build_ts_model  # noqa: E402
from ftc.resources import VALIDATION_DIR  # noqa: E402
from ftc.synthesis.design import design_gains  # noqa: E402
from ftc.synthesis.robust import INPUTS, certify_box, l2_gain_fixed_p, near_unique  # noqa: E402
from ftc.synthesis.robust_design import design_box  # noqa: E402

TARGET_S = 30.0


def _times(wall: float, cpu: float) -> str:
    return f"wall {wall:.2f} s = {wall / TARGET_S:.2f} x target, cpu {cpu:.2f} s"


def _cells(row: dict[str, float | None]) -> str:
    return ", ".join(f"{w} {'-' if g is None else f'{g:.4g}'}" for w, g in row.items())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--box", default=str(VALIDATION_DIR / "boxes" / "all_20pct.toml"))
    ap.add_argument("--outputs", default="full,partial")
    ap.add_argument("--polytope", default="box,hull")
    ap.add_argument("--no-design", action="store_true", help="time the certificate only")
    args = ap.parse_args()
    box = load_box(args.box)
    print(f"import cvxpy: {T_IMPORT:.3f} s (once per process)")
    print(f"box: {box.label()}")
    for outputs in args.outputs.split(","):
        ts = build_ts_model(Params(), outputs)
        gains = design_gains(ts, params=Params())
        for kind in args.polytope.split(","):
            t, c = time.perf_counter(), time.process_time()
            cert = certify_box(ts, gains, box, Params(), polytope=kind)
            wall, cpu = time.perf_counter() - t, time.process_time() - c
            rs = cert.system
            distinct = near_unique(rs.A).size
            rate = "none" if cert.decay_rate is None else f"{cert.decay_rate:.4f}"
            print(
                f"certificate {outputs:8} {kind:5} vertices {rs.index.shape[0]:4} "
                f"({rs.polytope.points.shape[0]} points x 8, {distinct} distinct)  "
                f"decay {rate} 1/s (frozen bound {cert.frozen_bound:.4f})  "
                f"certified {cert.certified}  {_times(wall, cpu)}"
            )
            for out, row in cert.gains_l2.items():
                print(f"{'':15}L2 to {out}: {_cells(row)}")
            if cert.P is not None and cert.gains_l2:  # the no-SDP bound, for comparison
                c, P = time.process_time(), cert.P
                for out, cz in rs.output_rows().items():
                    fp = {w: l2_gain_fixed_p(rs.A, getattr(rs, f"B{w}"), cz, P) for w in INPUTS}
                    print(f"{'':15}fixed-P (decay's P) to {out}: {_cells(fp)}")
                print(f"{'':15}fixed-P bounds: cpu {time.process_time() - c:.2f} s")
        if args.no_design:
            continue
        t, c = time.perf_counter(), time.process_time()
        res = design_box(ts, box, Params(), min_decay=0.3, polytope="hull")
        wall, cpu = time.perf_counter() - t, time.process_time() - c
        cert = res.certificate
        rate = "none" if cert is None or cert.decay_rate is None else f"{cert.decay_rate:.4f}"
        nv = 0 if cert is None else cert.system.index.shape[0]
        print(
            f"design      {outputs:8} hull  vertices {nv:4}  candidates {len(res.tried)} + "
            f"scan {len(res.scan)}  scale {res.scale:.4f}  decay {rate} 1/s  "
            f"target met {res.target_met}  {_times(wall, cpu)}"
        )
        if res.binding:
            print(f"{'':15}binding: {res.binding}")


if __name__ == "__main__":
    main()
