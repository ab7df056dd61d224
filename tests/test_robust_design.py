"""The robust design over a parameter box (``ftc design --box``), re-checked independently.

References: the frozen closed loop of :func:`robust_loop.frozen_loop`, written from the
plant (123) through its T-S vertices rebuilt at each sampled plant, (5), (7) and (8), not
through ``ftc.synthesis.robust``; its eigenvalues at seeded random plants and memberships
inside the box and at every corner must all be at least as fast as the certified decay.
"""

from __future__ import annotations

import numpy as np
import pytest
from robust_loop import frozen_loop

from ftc.cli import main
from ftc.config.box import load_box
from ftc.control.gains import load_gains
from ftc.model.params import Params
from ftc.model.ts import build_ts_model
from ftc.synthesis.robust_design import design_box

#: Small box (hull of 4 ratio points x 8 membership vertices).
SMALL = "k = 0.2, Jl = 0.2"

#: A box whose tracking LMI is infeasible at 0.36 1/s (k down to 5 %), feasible at scale 0.5.
TOO_LARGE = "k = [0.05, 1.0]"


def slowest_frozen(g, box, n_random: int, seed: int) -> float:
    """Largest real part of the frozen loop's eigenvalues over the box's corners (5
    memberships each) and ``n_random`` seeded random plants and memberships inside it."""
    rng = np.random.default_rng(seed)
    worst = -np.inf
    for plant in box.corners(Params()):
        for mu in np.linspace(0, 1, 5):
            worst = max(worst, np.linalg.eigvals(frozen_loop(g, plant, mu)).real.max())
    for _ in range(n_random):
        fac = {n: rng.uniform(*box.factors[n]) for n in box.factors}
        ev = np.linalg.eigvals(frozen_loop(g, Params().scaled(fac), rng.uniform()))
        worst = max(worst, ev.real.max())
    return float(worst)


@pytest.mark.parametrize("outputs", ["full", "partial"])
def test_box_design_holds_at_frozen_points(outputs):
    """A small box: certified at 0.3 1/s, and no frozen plant in the box (corners, 100
    seeded random points and memberships) is slower than the certified decay."""
    box = load_box(SMALL)
    res = design_box(build_ts_model(Params(), outputs), box, Params(), min_decay=0.3, l2=False)
    assert res.target_met and res.gains is not None and res.certificate is not None
    rate = res.certificate.decay_rate
    assert rate is not None and rate >= 0.3
    assert slowest_frozen(res.gains, box, 100, seed=3) <= -rate
    assert res.gains.settings["method"] == "lmi-box"


def test_box_too_large_reports_largest_scale():
    """Asked for a box where the target fails (the tracking LMI is infeasible), the design
    bisects the scale, names the binding constraint, and the gains of the largest certified
    scale hold at frozen points of that scaled box."""
    box = load_box(TOO_LARGE)
    res = design_box(
        build_ts_model(Params(), "full"), box, Params(), min_decay=0.3, scale_steps=2, l2=False
    )
    assert not res.target_met and res.scan and "tracking LMI" in res.binding
    assert res.gains is not None and 0 < res.scale < 1
    assert res.gains.settings["box_scale"] == res.scale
    scaled = box.scaled(res.scale)
    rate = res.certificate.decay_rate
    assert rate >= 0.3
    assert slowest_frozen(res.gains, scaled, 30, seed=5) <= -rate


def test_box_with_no_certified_scale_is_reported():
    """Partial outputs on the same box: neither scale tried (0.5, 0.25) is certified, so no
    gains are returned, and the binding constraint is named."""
    res = design_box(
        build_ts_model(Params(), "partial"), load_box(TOO_LARGE), Params(), scale_steps=2, l2=False
    )
    assert res.gains is None and res.scale == 0.0 and len(res.scan) == 2
    assert not any(row["certified"] for row in res.scan) and res.binding


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--box", "bogus = 0.1"], "--box: unknown key 'bogus'"),
        (["--box", "m = 1.5"], "m"),
        (["--box", "/nonexistent/box.toml"], "/nonexistent/box.toml"),
        (["--box", "all = 0.2", "--method", "paper"], "--method lmi only"),
        (["--box", "all = 0.2", "--min-decay", "-1"], "--min-decay"),
        (["--box", "all = 0.2", "--kd", "1,0,0,0"], "--kd"),
        (["--min-decay", "0.3"], "--box designs only"),
    ],
)
def test_cli_bad_box_specs_are_one_line(argv, message, capsys):
    assert main(["design", *argv]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and message in err, err


def test_cli_box_design_writes_certified_gains(tmp_path, capsys):
    out = tmp_path / "robust.json"
    rc = main(["design", "--box", SMALL, "--out", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "the whole box is certified" in text
    g = load_gains(out)
    assert g.settings["box_scale"] == 1.0 and g.provenance["robust_certificate"]["certified"]
    # the written file is certified by ftc certify --box on the same box (exit 0)
    assert (
        main(["certify", str(out), "--box", SMALL, "--polytope", "hull", "--min-decay", "0.3"]) == 0
    )
