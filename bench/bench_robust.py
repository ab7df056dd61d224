"""Wall time of the robust certificate over a parameter box (target: under 30 s).

Run: ``.venv/bin/python bench/bench_robust.py [--box validation/boxes/all_20pct.toml]
[--outputs full,partial] [--polytope box,hull]``. A script, not a timed test. For each case
it prints the vertex count (polytope points times membership vertices), the number of
distinct vertices the LMIs are solved on, the certified decay rate, the frozen-vertex bound,
the L2-gain bounds and the wall time against the target. There is no robust design
(``ftc design --box``) yet, so only the certificate is timed.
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
from ftc.synthesis.robust import certify_box, near_unique  # noqa: E402

TARGET_S = 30.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--box", default=str(VALIDATION_DIR / "boxes" / "all_20pct.toml"))
    ap.add_argument("--outputs", default="full,partial")
    ap.add_argument("--polytope", default="box,hull")
    args = ap.parse_args()
    box = load_box(args.box)
    print(f"import cvxpy: {T_IMPORT:.3f} s (once per process)")
    print(f"box: {box.label()}")
    for outputs in args.outputs.split(","):
        ts = build_ts_model(Params(), outputs)
        gains = design_gains(ts, params=Params())
        for kind in args.polytope.split(","):
            t = time.perf_counter()
            cert = certify_box(ts, gains, box, Params(), polytope=kind)
            wall = time.perf_counter() - t
            rs = cert.system
            distinct = near_unique(rs.A).size
            rate = "none" if cert.decay_rate is None else f"{cert.decay_rate:.4f}"
            print(
                f"{outputs:8} {kind:5} vertices {rs.index.shape[0]:4} "
                f"({rs.polytope.points.shape[0]} points x 8, {distinct} distinct)  "
                f"decay {rate} 1/s (frozen bound {cert.frozen_bound:.4f})  "
                f"certified {cert.certified}  wall {wall:.2f} s = {wall / TARGET_S:.2f} x target"
            )
            for out, row in cert.gains_l2.items():
                cells = ", ".join(f"{w} {'-' if g is None else f'{g:.4g}'}" for w, g in row.items())
                print(f"{'':15}L2 to {out}: {cells}")


if __name__ == "__main__":
    main()
