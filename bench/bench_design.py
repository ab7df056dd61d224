"""Wall time of ``design_gains`` plus ``certify`` (target: under 2 s together).

Run: ``.venv/bin/python bench/bench_design.py [--repeat 3]``. A script, not a timed
test. Reports the import time of cvxpy separately (paid once per process), then for each
case the best and median of the repeats.
"""

from __future__ import annotations

import argparse
import statistics
import time

t0 = time.perf_counter()
import cvxpy  # noqa: E402,F401

T_IMPORT = time.perf_counter() - t0

from ftc.model.params import Params  # noqa: E402
from ftc.model.ts import build_ts_model  # noqa: E402
from ftc.synthesis.certificate import certify  # noqa: E402
from ftc.synthesis.design import design_gains  # noqa: E402

CASES = {
    "full (C = I4)": (None, "full"),
    "partial (C = [I3 0])": (None, "partial"),
    "full, k halved": (Params().scaled({"k": 0.5}), "full"),
}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print(f"import cvxpy: {T_IMPORT:.3f} s (once per process)")
    print(f"{'case':24} {'design s':>9} {'certify s':>10} {'total s':>8}  decay (whole/trk/est)")
    for label, (params, outputs) in CASES.items():
        ts = build_ts_model(params, outputs)
        d_t, c_t = [], []
        for _ in range(args.repeat):
            t = time.perf_counter()
            g = design_gains(ts)
            d_t.append(time.perf_counter() - t)
            t = time.perf_counter()
            cert = certify(ts, g)
            c_t.append(time.perf_counter() - t)
        tot = [a + b for a, b in zip(d_t, c_t, strict=True)]
        print(
            f"{label:24} {statistics.median(d_t):9.3f} {statistics.median(c_t):10.3f} "
            f"{statistics.median(tot):8.3f}  {cert.decay_rate:.3f}/{cert.tracking_decay:.3f}/"
            f"{cert.estimation_decay:.3f} {'certified' if cert.certified else 'NOT certified'}"
        )
    print(f"(median of {args.repeat}; target total < 2 s)")


if __name__ == "__main__":
    main()
