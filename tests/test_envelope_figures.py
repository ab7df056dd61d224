"""The docs' envelope figures: one per shipped quantity, small, referenced; the comparison
figure draws every envelope it is given.

The committed PNGs are checked against the shipped files (``validation/envelopes/``: one
figure per quantity, ``Q_design`` and ``Q_paper`` sharing one) and against the docs that
show them; the drawing is checked on two hand-written ``envelope.json`` contents by the
colours of their series in the decoded pixels (matplotlib's own PNG reader).
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def test_one_small_referenced_figure_per_shipped_quantity() -> None:
    from ftc.resources import VALIDATION_DIR

    stems = {f.stem for f in (VALIDATION_DIR / "envelopes").glob("*.toml")}
    quantities = {re.sub(r"_(design|paper)$", "", s) for s in stems}
    figures = {p.stem.removeprefix("envelope_"): p for p in (REPO / "docs" / "img").glob(
        "envelope_*.png")}  # fmt: skip
    assert set(figures) == quantities
    docs = (REPO / "docs" / "envelope.md").read_text()
    for q, p in figures.items():
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
        assert p.stat().st_size < 150_000, (p, p.stat().st_size)
        assert f"(img/envelope_{q}.png)" in docs


def _report(hi: float, boundary: tuple[float, float]) -> dict:
    xs = np.linspace(0.0, hi, 9)
    mid = 0.5 * sum(boundary)
    return {
        "scenario": "synthetic", "gains": {"name": "g"},
        "vary": [{"quantity": "fault.0.value", "lo": 0.0, "hi": hi}],
        "results": [{"criterion": "track_rms.theta_l <= 1", "status": "boundary",
                     "boundaries": [{"lo": boundary[0], "hi": boundary[1], "passes": "below"}]}],
        "points": [{"values": [float(x)], "passed": [bool(x < mid)],
                    "margin_rel": [float((mid - x) / hi)]} for x in xs],
    }  # fmt: skip


def test_compare_figure_draws_each_envelope_in_its_colour(tmp_path: Path) -> None:
    import matplotlib.image as mpimg

    from ftc.io.envelope_figure import SERIES, compare_figure

    wide, narrow = _report(5.0, (3.4, 3.5)), _report(0.2, (0.002, 0.003))
    out = compare_figure([wide, narrow], ["design", "paper"], tmp_path / "c.png")
    img = mpimg.imread(out)[..., :3]
    for colour in SERIES[:2]:
        rgb = np.array([int(colour[i : i + 2], 16) / 255 for i in (1, 3, 5)])
        near = np.abs(img - rgb).max(axis=-1) < 0.05
        assert near.sum() > 50, colour  # the series' line and markers are drawn
