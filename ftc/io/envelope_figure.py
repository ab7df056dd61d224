"""The figure of an envelope search: each criterion's margin along the varied quantity
(one quantity), or the tolerated region of the plane with its boundary curve (two).

Drawn from ``envelope.json`` alone (its ``points`` and ``results``; schema in
docs/envelope.md), as PNG with matplotlib's headless Agg backend, written atomically.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ftc.files.atomic import atomic_write, check_png

__all__ = ["envelope_figure"]

PASS, FAIL = "#1a7f37", "#cf222e"


def _margins(report: dict[str, Any], i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points' coordinates (n, q), criterion ``i``'s relative margin and verdict."""
    pts = report.get("points") or []
    xy = np.array([p["values"] for p in pts], dtype=float).reshape(len(pts), -1)
    margin = np.array(
        [np.nan if p["margin_rel"][i] is None else p["margin_rel"][i] for p in pts], dtype=float
    )
    passed = np.array([bool(p["passed"][i]) for p in pts], dtype=bool)
    return xy, margin, passed


def _one_quantity(ax: plt.Axes, report: dict[str, Any], i: int, name: str) -> None:
    xy, margin, passed = _margins(report, i)
    order = np.argsort(xy[:, 0])
    x, m, ok = xy[order, 0], margin[order], passed[order]
    shown = np.clip(np.nan_to_num(m, nan=-1.0, neginf=-1.0, posinf=1.0), -1.0, 1.0)
    ax.plot(x, shown, color="#57606a", lw=1, zorder=1)
    ax.scatter(x[ok], shown[ok], color=PASS, s=18, label="passes", zorder=2)
    ax.scatter(x[~ok], shown[~ok], color=FAIL, s=18, label="fails", zorder=2)
    for b in report["results"][i]["boundaries"]:
        ax.axvspan(b["lo"], b["hi"], color="#d4a72c", alpha=0.35, lw=0)
        ax.axvline(0.5 * (b["lo"] + b["hi"]), color="#9a6700", lw=1, ls="--")
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_ylabel("margin / |threshold| (clipped to +-1)")
    ax.set_xlabel(name)


def _two_quantities(ax: plt.Axes, report: dict[str, Any], i: int, names: list[str]) -> None:
    xy, _, passed = _margins(report, i)
    ax.scatter(xy[passed, 0], xy[passed, 1], color=PASS, s=14, label="passes")
    ax.scatter(xy[~passed, 0], xy[~passed, 1], color=FAIL, s=14, label="fails")
    crit = report["results"][i]["criterion"]
    line = [
        (r["at"][names[0]], 0.5 * (b["lo"] + b["hi"]))
        for r in report["results"]
        if r["criterion"] == crit and "at" in r
        for b in r["boundaries"][:1]
    ]
    if line:
        lx, ly = zip(*sorted(line), strict=True)
        ax.plot(lx, ly, color="#9a6700", lw=1.5, ls="--", label="boundary")
    ax.set_xlabel(names[0])
    ax.set_ylabel(names[1])


def envelope_figure(report: dict[str, Any], path: Path) -> Path | None:
    """Write the figure of ``report`` (``envelope.json``'s content) to ``path``; None when
    no point was evaluated. One panel per criterion."""
    if not report.get("points"):
        return None
    names = [q["quantity"] for q in report["vary"]]
    crits = list(dict.fromkeys(r["criterion"] for r in report["results"]))
    fig, axes = plt.subplots(len(crits), 1, figsize=(7.5, 3.0 * len(crits)), squeeze=False)
    for i, crit in enumerate(crits):
        ax = axes[i, 0]
        if len(names) == 1:
            _one_quantity(ax, report, i, names[0])
        else:
            _two_quantities(ax, report, i, names)
        ax.set_title(crit, fontsize=10)
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle(f"envelope of {report.get('scenario', '?')} ({report['gains']['name']})")
    fig.tight_layout()
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=100), check_png)
    finally:
        plt.close(fig)
    return path
