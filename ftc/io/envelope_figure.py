"""The figure of an envelope search: each criterion's margin along the varied quantity
(one quantity), or the tolerated region of the plane with its boundary curve (two).

Drawn from ``envelope.json`` alone (its ``points`` and ``results``; schema in
docs/envelope.md), as PNG with matplotlib's headless Agg backend, written atomically.
Where the saturation certificate has a region (``certificate.saturation.inside_range``)
the certified span is shaded. :func:`compare_figure` draws several envelopes of the same
quantity and criteria (the gains sets compared) in one figure, one colour each.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from ftc.files.atomic import atomic_write, check_png

__all__ = ["compare_figure", "envelope_figure"]

PASS, FAIL = "#1a7f37", "#cf222e"
#: One colour per envelope in :func:`compare_figure`, and the certified span's.
SERIES = ("#0969da", "#bc4c00", "#8250df", "#1b7c83")
CERTIFIED = "#8c959f"


def _margins(report: dict[str, Any], i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The points' coordinates (n, q), criterion ``i``'s relative margin and verdict."""
    pts = report.get("points") or []
    xy = np.array([p["values"] for p in pts], dtype=float).reshape(len(pts), -1)
    margin = np.array(
        [np.nan if p["margin_rel"][i] is None else p["margin_rel"][i] for p in pts], dtype=float
    )
    passed = np.array([bool(p["passed"][i]) for p in pts], dtype=bool)
    return xy, margin, passed


def _certified(ax: plt.Axes, report: dict[str, Any], label: str) -> None:
    """Shade the saturation certificate's span along the (first) quantity, if any."""
    span = ((report.get("certificate") or {}).get("saturation") or {}).get("inside_range")
    if span:
        ax.axvspan(span[0][0], span[0][1], facecolor="none", edgecolor=CERTIFIED,
                   hatch="//", lw=0, label=label)  # fmt: skip


def _one_quantity(
    ax: plt.Axes, report: dict[str, Any], i: int, name: str, color: str | None = None,
    label: str = "",
) -> None:
    """Criterion ``i``'s margin along the quantity: by verdict (``color`` None) or, in a
    comparison, in one colour with hollow markers where it fails."""
    xy, margin, passed = _margins(report, i)
    order = np.argsort(xy[:, 0])
    x, m, ok = xy[order, 0], margin[order], passed[order]
    shown = np.clip(np.nan_to_num(m, nan=-1.0, neginf=-1.0, posinf=1.0), -1.0, 1.0)
    if color is None:
        ax.plot(x, shown, color="#57606a", lw=1, zorder=1)
        ax.scatter(x[ok], shown[ok], color=PASS, s=18, label="passes", zorder=2)
        ax.scatter(x[~ok], shown[~ok], color=FAIL, s=18, label="fails", zorder=2)
        _certified(ax, report, "certified (saturation certificate)")
    else:
        ax.plot(x, shown, color=color, lw=1.2, zorder=1, label=label)
        ax.scatter(x[ok], shown[ok], color=color, s=14, zorder=2)
        ax.scatter(x[~ok], shown[~ok], facecolors="white", edgecolors=color, s=14, zorder=2)
        _certified(ax, report, f"{label}: certified (saturation)")
    for b in report["results"][i]["boundaries"]:
        ax.axvspan(b["lo"], b["hi"], color=color or "#d4a72c", alpha=0.35, lw=0)
        ax.axvline(0.5 * (b["lo"] + b["hi"]), color=color or "#9a6700", lw=1, ls="--")
    ax.axhline(0.0, color="black", lw=0.8)
    ax.set_ylabel("margin / |threshold| (clipped to +-1)")
    ax.set_xlabel(name)


def _two_quantities(
    ax: plt.Axes, report: dict[str, Any], i: int, names: list[str], color: str | None = None,
    label: str = "",
) -> None:
    """The plane's points by verdict and the boundary curve (``color``: a comparison's
    series, its boundary in that colour and its points faint)."""
    xy, _, passed = _margins(report, i)
    alpha = 1.0 if color is None else 0.35
    ax.scatter(xy[passed, 0], xy[passed, 1], color=PASS, s=14, alpha=alpha,
               label="passes" if color is None else None)  # fmt: skip
    ax.scatter(xy[~passed, 0], xy[~passed, 1], color=FAIL, s=14, alpha=alpha,
               label="fails" if color is None else None)  # fmt: skip
    crit = report["results"][i]["criterion"]
    line = [
        (r["at"][names[0]], 0.5 * (b["lo"] + b["hi"]))
        for r in report["results"]
        if r["criterion"] == crit and "at" in r
        for b in r["boundaries"][:1]
    ]
    if line:
        lx, ly = zip(*sorted(line), strict=True)
        ax.plot(lx, ly, color=color or "#9a6700", lw=1.5, ls="--",
                label=f"{label} boundary" if label else "boundary")  # fmt: skip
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
        _label_panel(ax, crit, 8)
    fig.suptitle(f"envelope of {report.get('scenario', '?')} ({report['gains']['name']})")
    return _save(fig, path, 100)


def _label_panel(ax: plt.Axes, title: str, legend_size: int) -> None:
    ax.set_title(title, fontsize=10)
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=legend_size)


def _save(fig: plt.Figure, path: Path, dpi: int) -> Path:
    """Lay out, write ``path`` atomically as PNG, close the figure."""
    fig.tight_layout()
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=dpi), check_png)
    finally:
        plt.close(fig)
    return path


def compare_figure(
    reports: list[dict[str, Any]], labels: list[str], path: Path, title: str = ""
) -> Path:
    """One figure of several envelopes over the same quantities and criteria (``reports``,
    ``envelope.json`` contents; ``labels`` one each, e.g. the gains sets): per criterion a
    panel, each envelope's margins (one quantity) or boundary curve (two) in its colour,
    its boundary brackets shaded. The quantity axis is symmetric-logarithmic when the
    ranges differ by more than ten times (a narrow range beside a wide one)."""
    names = [q["quantity"] for q in reports[0]["vary"]]
    crits = list(dict.fromkeys(r["criterion"] for r in reports[0]["results"]))
    fig, axes = plt.subplots(len(crits), 1, figsize=(7.5, 2.8 * len(crits)), squeeze=False)
    his = [abs(float(r["vary"][0]["hi"])) for r in reports]
    wide = max(his) > 10 * min(his) > 0
    for i, crit in enumerate(crits):
        ax = axes[i, 0]
        for k, (rep, label) in enumerate(zip(reports, labels, strict=True)):
            j = [r["criterion"] for r in rep["results"]].index(crit)
            color = SERIES[k % len(SERIES)]
            if len(names) == 1:
                _one_quantity(ax, rep, j, names[0], color, label)
            else:
                _two_quantities(ax, rep, j, names, color, label)
        if wide and len(names) == 1:
            ax.set_xscale("symlog", linthresh=min(his) / 10)
            ax.set_xlim(min(float(r["vary"][0]["lo"]) for r in reports), max(his))
        if len(names) == 1:
            ax.set_ylabel("margin / |threshold|")
        _label_panel(ax, crit, 7)
    fig.suptitle(title or f"envelopes of {' / '.join(labels)}", fontsize=11)
    return _save(fig, path, 80)
