"""Draw the docs' figures of the shipped envelopes: the gains sets compared, one figure per
quantity.

Run: ``.venv/bin/python scripts/envelope_figures.py DIR [--out docs/img]``, where ``DIR``
holds one finished search per shipped envelope file, ``DIR/NAME/envelope.json`` (as
``bench/bench_envelope.py --all --points 8 --keep DIR`` writes them; ``ftc envelope
envelopes/NAME --out DIR/NAME`` writes one). Files named ``Q_design`` and ``Q_paper`` are
one quantity ``Q`` for the two gains sets and share the figure ``envelope_Q.png``
(:func:`ftc.io.envelope_figure.compare_figure`); a file without its pair has its own.
These PNGs are the one kind of generated file committed (docs/envelope.md says how they
were made); everything else stays out of git.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ftc.io.envelope_figure import compare_figure

#: How each gains set is labelled in the figures.
LABELS = {"design": "design (certified LMI gains)", "paper": "paper (printed gains)"}


def groups(root: Path) -> dict[str, list[tuple[str, dict]]]:
    """``Q -> [(gains set, report), ...]`` of the searches under ``root``."""
    out: dict[str, list[tuple[str, dict]]] = {}
    for f in sorted(root.glob("*/envelope.json")):
        stem = f.parent.name
        q, _, which = stem.rpartition("_")
        if which not in LABELS:
            q, which = stem, ""
        out.setdefault(q, []).append((which, json.loads(f.read_text())))
    for members in out.values():
        members.sort(key=lambda m: list(LABELS).index(m[0]) if m[0] in LABELS else 0)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path, help="directory of finished searches, DIR/NAME/")
    ap.add_argument("--out", type=Path, default=Path("docs") / "img")
    args = ap.parse_args()
    found = groups(args.dir)
    if not found:
        raise SystemExit(f"scripts/envelope_figures.py: no */envelope.json under {args.dir}")
    args.out.mkdir(parents=True, exist_ok=True)
    for q, members in found.items():
        reps = [r for _, r in members]
        labels = [LABELS.get(w, r["gains"]["name"]) for w, r in members]
        quantity = reps[0]["vary"][-1]["quantity"]
        path = compare_figure(reps, labels, args.out / f"envelope_{q}.png",
                              title=f"{q}: tolerated {quantity}")  # fmt: skip
        print(f"{path} ({path.stat().st_size / 1024:.0f} KB)")


if __name__ == "__main__":
    main()
