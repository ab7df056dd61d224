"""The paper's figures 3 to 8 from a validation run, as PNG (matplotlib, headless Agg).

Figures are drawn from the trajectory tables of the paper suite (``validation/paper``);
a figure whose runs are not in the suite is skipped. Each PNG is written atomically.

Legends go where matplotlib's ``loc="best"`` puts them, found once per legend by
:func:`best_legend_loc` (matplotlib repeats its search twice per draw, over every vertex of
the 60,000-point lines: a third of the figures' time). Each figure is created at the
resolution it is saved at (:data:`DPI`), so the search sees the drawn pixel coordinates.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.legend import Legend
from matplotlib.path import Path as MPath
from matplotlib.transforms import Bbox

from ftc.files.atomic import atomic_write, check_png

#: Resolution of the PNGs [dots per inch]; figures are created and saved at it.
DPI = 110

NO_FAULT, NO_FTC, FTC = "a_no_fault", "b_fault_no_ftc", "c_fault_ftc_design"
PRINTED, CORRECTED = "d_fault_ftc_paper_printed", "e_fault_ftc_paper_corrected"
LABELS = {
    NO_FAULT: "without fault",
    NO_FTC: "with fault, without PID-FTTC",
    FTC: "with fault and PID-FTTC (certified design)",
    PRINTED: "printed gains, printed observer",
    CORRECTED: "printed gains, corrected observer",
}


def _subplots(*args: int, **kw: Any) -> tuple[plt.Figure, Any]:
    return plt.subplots(*args, dpi=DPI, **kw)


def _badness(box: Bbox, path: MPath) -> int:
    """Vertices of ``path`` strictly inside ``box`` plus 1 if the path crosses it: matplotlib's
    ``box.count_contains(path.vertices) + path.intersects_bbox(box, filled=False)``. For a
    polyline whose x increases (a time series) both look only at the vertices in, and the
    segments reaching into, the box's x span (two vertices beyond it on each side, for a
    vertex exactly on its edge): the same numbers."""
    v = np.asarray(path.vertices, dtype=float)
    x = v[:, 0]
    if path.codes is None and len(x) > 1 and np.all(x[1:] > x[:-1]):
        lo = int(np.searchsorted(x, box.x0, "right"))
        hi = int(np.searchsorted(x, box.x1, "left"))
        inside = v[lo:hi]
        n = int(((inside[:, 1] > box.y0) & (inside[:, 1] < box.y1)).sum())
        path = MPath(v[max(lo - 2, 0) : hi + 2])
    else:
        n = int(box.count_contains(v))
    return n + bool(path.intersects_bbox(box, filled=False))


def best_legend_loc(ax: plt.Axes, leg: Legend) -> int:
    """The location code matplotlib's ``loc="best"`` chooses for ``leg`` in ``ax``.

    The same search as matplotlib's (3.11): for the codes 1 to 10 in order, the legend's
    box at that code; its badness is the number of line vertices strictly inside it plus
    the number of lines crossing it (:func:`_badness`); the first code of least badness
    wins (the search stops at a badness of 0). Only for axes holding nothing but lines
    (these figures); other artists raise ValueError. Departs from matplotlib only in being
    run once, before the draw, instead of twice per draw.
    """
    others = (ax.patches, ax.collections, ax.texts, ax.tables, ax.images)
    if any(len(a) for a in others):
        raise ValueError("best_legend_loc: the axes hold artists other than lines")
    canvas = ax.figure.canvas
    if not isinstance(canvas, FigureCanvasAgg):
        raise ValueError("best_legend_loc: needs an Agg canvas")
    ax.get_xlim(), ax.get_ylim()  # settle the autoscaled limits
    renderer = canvas.get_renderer()
    paths = [ln.get_transform().transform_path(ln.get_path()) for ln in ax.get_lines()]
    best: tuple[int, int] | None = None
    for code in range(1, len(Legend.codes)):
        leg.set_loc(code)
        box = leg.get_window_extent(renderer)
        badness = sum(_badness(box, p) for p in paths)
        if best is None or badness < best[0]:
            best = (badness, code)
        if badness == 0:
            break
    assert best is not None
    return best[1]


def _legend(ax: plt.Axes, fontsize: float = 8) -> None:
    leg = ax.legend(fontsize=fontsize)
    leg.set_loc(best_legend_loc(ax, leg))


def _save(fig: plt.Figure, path: Path) -> Path:
    try:
        atomic_write(path, lambda tmp: fig.savefig(tmp, format="png", dpi=DPI), check_png)
    finally:
        plt.close(fig)
    return path


def paper_figures(trajs: dict[str, dict[str, np.ndarray]], out: Path) -> list[Path]:
    """Write figures 3-8 for the runs present in ``trajs`` (name -> trajectory columns)."""
    written: list[Path] = []
    if FTC in trajs:
        c = trajs[FTC]
        fig, ax = _subplots(figsize=(8, 3.8))
        ax.plot(c["t"], c["f"], "k", lw=1.3, label="f(t)", zorder=5)
        ax.plot(c["t"], c["fhat"], "C0", label=r"$\hat f$ (certified design)")
        for name, style in ((PRINTED, "C3--"), (CORRECTED, "C2:")):
            if name in trajs:
                ax.plot(
                    trajs[name]["t"], trajs[name]["fhat"], style, label=rf"$\hat f$, {LABELS[name]}"
                )
        ax.set(xlabel="t [s]", ylabel="[V]", title="Fig. 3: actuator fault and its estimate")
        _legend(ax)
        written.append(_save(fig, out / "fig3_fault_estimate.png"))

        fig, ax = _subplots(figsize=(8, 3.8))
        ax.plot(c["t"], c["u"], "k", label="nominal u(t)")
        ax.plot(c["t"], c["u_f"], "C0", lw=0.8, label=r"PID-FTTC $u_f$ (certified design)")
        if PRINTED in trajs:
            ax.plot(trajs[PRINTED]["t"], trajs[PRINTED]["u_f"], "C3", lw=0.6, alpha=0.7,
                    label=r"$u_f$, " + LABELS[PRINTED])  # fmt: skip
        ax.set(xlabel="t [s]", ylabel="[V]", title="Fig. 4: nominal and PID-FTTC signals")
        _legend(ax)
        written.append(_save(fig, out / "fig4_control.png"))

        for num, (col, label) in enumerate(
            (("theta_m", r"$y_1 = \theta_m$ [rad]"), ("omega_m", r"$y_2 = \omega_m$ [rad/s]"),
             ("theta_l", r"$y_3 = \theta_l$ [rad]")), start=5):  # fmt: skip
            fig, ax = _subplots(figsize=(8, 3.8))
            ax.plot(c["t"], c[f"ref_{col}"], "k", lw=2, label="reference model")
            for name, style in ((NO_FAULT, "C2"), (NO_FTC, "C3"), (FTC, "C0")):
                if name in trajs:
                    ax.plot(trajs[name]["t"], trajs[name][col], style, lw=0.8, label=LABELS[name])
            ax.set(xlabel="t [s]", ylabel=label, title=f"Fig. {num}: output {label.split('=')[0]}$")
            _legend(ax)
            written.append(_save(fig, out / f"fig{num}_{col}.png"))

        fig, axs = _subplots(4, 1, figsize=(8, 7), sharex=True)
        for ax, col in zip(axs, ("theta_m", "omega_m", "theta_l", "omega_l"), strict=True):
            ax.plot(c["t"], c[col] - c[f"est_{col}"], "C0", lw=0.8)
            ax.set_ylabel(f"{col} error", fontsize=8)
        axs[0].set_title("Fig. 8: errors between faulty states and their estimates")
        axs[-1].set_xlabel("t [s]")
        written.append(_save(fig, out / "fig8_estimation_errors.png"))
    return written
