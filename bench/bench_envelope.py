"""Wall time of shipped envelopes and runs per boundary point, batched against bisection.

Run: ``.venv/bin/python bench/bench_envelope.py [NAME ... | --all] [--points K ...]
[--workers N] [--keep DIR]`` (names of ``validation/envelopes/`` files, default
``bias_design``; ``--all`` every shipped file). A script, not a timed test.
For each envelope and each ``K`` (points per bracket per round; ``K = 1`` is plain
bisection) it runs the search into a fresh temporary directory (``ftc.envelope.run``) and
prints wall and CPU time, rounds, runs, runs per boundary point found, and each criterion's
bracket; then the ratio of every ``K``'s wall time to bisection's, measured in this one run
on this machine (shared and noisy: compare ratios, not seconds), and the totals.
``--keep DIR`` writes each search to ``DIR/NAME`` (``DIR/NAME-K`` for several ``K``)
instead of a temporary directory: ``scripts/envelope_figures.py DIR`` draws the docs'
figures from them.
"""

from __future__ import annotations

import argparse
import io
import tempfile
import time
from pathlib import Path

from ftc.config.box import load_box
from ftc.envelope.run import run_envelope
from ftc.envelope.spec import build_spec, load_target


def _bracket(b: dict[str, float]) -> str:
    return f"[{b['lo']:.4g}, {b['hi']:.4g}]"


def run_one(
    name: str, points: int, workers: int, keep: Path | None = None
) -> dict[str, float | str]:
    """One search of the shipped envelope ``name`` with ``points`` per bracket (into
    ``keep`` when given, else a temporary directory)."""
    data, source, opts = load_target(f"envelopes/{name}")
    spec = build_spec(
        data, source, opts.get("vary") or [], criteria=opts.get("criteria"),
        resolution=opts.get("resolution"), points=points, grid=opts.get("grid", 5), notes=[],
    )  # fmt: skip
    box = load_box(opts["box"]) if opts.get("box") else None  # as ftc envelope does
    with tempfile.TemporaryDirectory() as tmp:
        where = keep if keep is not None else Path(tmp) / "env"
        wall, cpu = time.perf_counter(), time.process_time()
        out = run_envelope(spec, where, workers=workers, overwrite=keep is not None, box=box,
                           stream=io.StringIO())  # fmt: skip
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    rep = out.report
    brackets = "; ".join(
        f"{r['criterion']}: " + (", ".join(_bracket(b) for b in r["boundaries"]) or r["status"])
        for r in rep["results"]
    )
    per = rep["runs_per_boundary"]
    return {"wall": wall, "cpu": cpu, "rounds": rep["rounds"], "runs": rep["runs"],
            "per": float("nan") if per is None else per, "brackets": brackets}  # fmt: skip


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("names", nargs="*", default=["bias_design"])
    ap.add_argument("--points", type=int, nargs="+", default=[1, 4, 8])
    ap.add_argument("--workers", type=int, default=1)
    ap.add_argument("--all", action="store_true", help="every shipped envelope file")
    ap.add_argument("--keep", type=Path, help="write each search to KEEP/NAME")
    args = ap.parse_args()
    if args.all:
        from ftc.resources import VALIDATION_DIR

        args.names = sorted(f.stem for f in (VALIDATION_DIR / "envelopes").glob("*.toml"))
    print(f"{'envelope':18} {'K':>3} {'wall s':>8} {'cpu s':>8} {'rounds':>6} {'runs':>5} "
          f"{'runs/boundary':>13}  brackets")  # fmt: skip
    total = {"wall": 0.0, "cpu": 0.0, "runs": 0}
    for name in args.names:
        rows = {}
        for k in args.points:
            keep = None
            if args.keep is not None:
                keep = args.keep / (name if len(args.points) == 1 else f"{name}-{k}")
            rows[k] = r = run_one(name, k, args.workers, keep)
            for key in total:
                total[key] += float(r[key])
        for k, r in rows.items():
            print(f"{name:18} {k:3d} {r['wall']:8.1f} {r['cpu']:8.1f} {r['rounds']:6} "
                  f"{r['runs']:5} {r['per']:13.1f}  {r['brackets']}", flush=True)  # fmt: skip
        if 1 in rows:
            base = float(rows[1]["wall"])
            ratios = ", ".join(f"K={k}: {float(r['wall']) / base:.2f}" for k, r in rows.items())
            print(f"{name:18} wall time / bisection's: {ratios}")
    print(f"total: {len(args.names)} files, {int(total['runs'])} runs, {total['wall']:.1f} s "
          f"wall, {total['cpu']:.1f} s CPU")


if __name__ == "__main__":
    main()
