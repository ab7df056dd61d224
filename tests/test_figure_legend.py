"""Legend placement of the paper's figures (:func:`ftc.io.figures.best_legend_loc`) against
matplotlib's own ``loc="best"`` search: the same location, the same pixels.

Reference: matplotlib itself. Each case draws time series of 60,000 points (seeded,
shaped so that the search lands in several corners, and one all-noise case where no box
is free), once with ``loc="best"`` (matplotlib searches during the draw) and once with the
code :func:`best_legend_loc` found; the legend boxes and the rendered RGBA buffers must be
equal exactly.
"""

from __future__ import annotations

import numpy as np
import pytest

from ftc.io.figures import DPI, _subplots, best_legend_loc


def _draw(series: list[np.ndarray], t: np.ndarray, loc: str | int | None):
    import matplotlib.pyplot as plt

    fig, ax = _subplots(figsize=(8, 3.8))
    for k, y in enumerate(series):
        ax.plot(t, y, f"C{k}", lw=0.8, label=f"series {k}")
    leg = ax.legend(fontsize=8)
    code = None
    if loc is None:
        code = best_legend_loc(ax, leg)
        leg.set_loc(code)
    fig.canvas.draw()
    box = leg.get_window_extent(fig.canvas.get_renderer()).bounds
    pixels = np.asarray(fig.canvas.buffer_rgba()).copy()
    plt.close(fig)
    return code, box, pixels


def _cases() -> list[tuple[str, list[np.ndarray], np.ndarray]]:
    rng = np.random.default_rng(17)
    t = np.arange(60_000) * 1e-3
    noise = lambda s: s * rng.standard_normal(t.size)  # noqa: E731
    ramp = t / t[-1]
    return [
        ("rising", [ramp + noise(0.02), 0.8 * ramp + noise(0.01)], t),
        ("falling", [1 - ramp + noise(0.02), 0.9 - 0.8 * ramp], t),
        ("hump", [np.sin(np.pi * ramp) + noise(0.05), 0.5 * np.sin(np.pi * ramp)], t),
        ("dip", [-np.sin(np.pi * ramp) + noise(0.05)], t),
        ("steps", [np.where((t > 10) & (t < 20), 1.0, 0.0) + noise(0.01),
                   np.where(t > 40, -1.0, 0.0) + noise(0.3)], t),  # fmt: skip
        ("everywhere", [noise(1.0), noise(1.0), noise(1.0)], t),
    ]


@pytest.mark.parametrize("name,series,t", _cases(), ids=[c[0] for c in _cases()])
def test_best_legend_loc_is_matplotlibs_choice(
    name: str, series: list[np.ndarray], t: np.ndarray
) -> None:
    code, box, pixels = _draw(series, t, None)
    _, ref_box, ref_pixels = _draw(series, t, "best")
    assert box == ref_box, (name, code)
    assert np.array_equal(pixels, ref_pixels), name


def test_cases_reach_several_locations() -> None:
    codes = {_draw(s, t, None)[0] for _, s, t in _cases()}
    assert len(codes) >= 3, codes


def test_figures_are_drawn_at_the_saved_resolution() -> None:
    import matplotlib.pyplot as plt

    fig, _ = _subplots()
    assert fig.dpi == DPI
    plt.close(fig)
