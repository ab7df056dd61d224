"""The robust certificate over a parameter box: its polytope against the T-S
model rebuilt at the corners, a certified box re-checked by frozen-parameter eigenvalues of
a loop built here from the paper's equations, a rejected box has a bad point, and the CLI.

Every reference is independent of ``ftc.synthesis.robust``: the frozen loop below is written
from the plant (123) (through its T-S vertices at the sample), the reference model (5), the
observer (7) and the PID-FTTC law (8) with the model-based derivative, as the engine runs.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from robust_loop import frozen_loop

from ftc import FTCError
from ftc.cli import main
from ftc.config.box import load_box, parse_box
from ftc.control.gains import save_gains
from ftc.model.params import Params
from ftc.model.ts import build_ts_model
from ftc.synthesis.design import design_gains
from ftc.synthesis.robust import certify_box, plant_from_ratios, ratio_polytope

MK = "m = 0.2, k = 0.2"


@pytest.fixture(scope="module")
def designs():
    return {
        o: design_gains(build_ts_model(Params(), o), params=Params()) for o in ("full", "partial")
    }


def test_box_spec_parsing(tmp_path):
    box = load_box("all = 0.2, k = [0.5, 1.5]")
    assert box.factors["Jm"] == (0.8, 1.2) and box.factors["k"] == (0.5, 1.5)
    assert "g" not in box.factors
    f = tmp_path / "b.toml"
    f.write_text('description = "x"\nm = 0.1\n')
    assert load_box(str(f)).factors == {"m": (0.9, 1.1)}
    for bad in ({"kk": 0.1}, {"m": 1.5}, {"m": [1.2, 0.8]}, {"m": True}, {}):
        with pytest.raises(FTCError):
            parse_box(bad)
    with pytest.raises(FTCError, match="not a valid plant"):  # Jl shrinks below m h^2
        ratio_polytope(parse_box({"Jl": [0.001, 1.0], "m": [1, 50], "h": [1, 5]}), Params())


@pytest.mark.parametrize("kind", ["box", "hull"])
def test_polytope_vertices_match_ts_model_at_the_corners(kind):
    """Each polytope point's plant vertices equal the T-S model rebuilt from a physical
    plant with those ratios (Jm = 1, k = r1, Jl = k / r4, m g h = r5 Jl)."""
    nominal = Params()
    pt = ratio_polytope(load_box("all = 0.2"), nominal, kind)
    assert pt.points.shape == ((32, 5) if kind == "box" else (pt.points.shape[0], 5))
    for r in pt.points:
        Jl = r[0] / r[3]
        h = 0.01
        p = Params(Jm=1.0, k=r[0], Bv=r[1], Ktau=r[2], Jl=Jl, h=h, m=r[4] * Jl / (9.81 * h))
        ts = build_ts_model(p)
        for i, xi in enumerate((ts.hi, ts.lo)):
            A, B = plant_from_ratios(r, xi)
            np.testing.assert_allclose(A, ts.A[i], rtol=1e-12, atol=1e-12)
            np.testing.assert_allclose(B, ts.B[i], rtol=1e-12, atol=1e-12)
    if kind == "hull":  # every physical corner lies in the hull: its ratios are points
        corners = load_box("all = 0.2").corners(nominal)
        assert len(corners) == 2**7
        ts0 = build_ts_model(corners[5])
        r5 = np.array([ts0.A[0][1, 0], ts0.A[0][1, 1], ts0.B[0][1, 0], ts0.A[0][3, 0]])
        np.testing.assert_allclose(-r5[:2], pt.physical_corners[5][:2])
    else:  # the ratio box is the bounding box of the corners' ratios
        np.testing.assert_allclose(pt.lower, pt.physical_corners.min(axis=0))
        np.testing.assert_allclose(pt.upper, pt.physical_corners.max(axis=0))


def test_vertex_matrices_match_independent_frozen_loop(designs):
    """At a hull point (a physical corner) and mu = e_i the vertex (i, i, i) with the
    reference model appended has the eigenvalues of the frozen loop built here."""
    g = designs["partial"]
    ts = build_ts_model(Params(), "partial")
    box = load_box(MK)
    cert = certify_box(ts, g, box, Params(), polytope="hull", l2=False)
    rs = cert.system
    corners = box.corners(Params())
    for c_idx, plant in enumerate(corners):
        r = np.array([plant.k / plant.Jm, plant.Bv / plant.Jm, plant.Ktau / plant.Jm,
                      plant.k / plant.Jl, plant.mgh / plant.Jl])  # fmt: skip
        point = int(np.argmin(np.abs(rs.polytope.points - r).sum(axis=1)))
        np.testing.assert_allclose(rs.polytope.points[point], r, rtol=1e-12)
        for i in (0, 1):
            v = int(np.flatnonzero((rs.index == (point, i, i, i)).all(axis=1))[0])
            ours = np.sort_complex(np.linalg.eigvals(rs.A[v]))
            ref = np.sort_complex(np.linalg.eigvals(frozen_loop(g, plant, 1.0 - i)))
            np.testing.assert_allclose(ours, ref, atol=1e-8 * max(1, np.abs(ref).max()))
        assert c_idx < 4


@pytest.mark.parametrize("outputs", ["full", "partial"])
def test_certified_box_holds_at_random_frozen_points(designs, outputs):
    """No frozen loop inside the certified box is slower than the certified rate."""
    g = designs[outputs]
    ts = build_ts_model(Params(), outputs)
    box = load_box(MK)
    cert = certify_box(ts, g, box, Params(), polytope="hull", l2=False)
    assert cert.certified and cert.decay_rate is not None
    assert cert.decay_rate > (0.35 if outputs == "full" else 0.22)
    rng = np.random.default_rng(12)
    for _ in range(200):
        fac = {n: rng.uniform(*box.factors[n]) for n in box.factors}
        ev = np.linalg.eigvals(frozen_loop(g, Params().scaled(fac), rng.uniform()))
        assert ev.real.max() <= -cert.decay_rate, (fac, ev.real.max())


def test_rejected_box_has_a_bad_point(designs):
    """Asked for more than the frozen loops give, the certificate refuses, and a corner
    plant's frozen loop is indeed slower than asked."""
    g = designs["full"]
    ts = build_ts_model(Params(), "full")
    box = load_box(MK)
    slowest = max(
        np.linalg.eigvals(frozen_loop(g, p, mu)).real.max()
        for p in box.corners(Params())
        for mu in np.linspace(0, 1, 5)
    )
    asked = -slowest + 0.01
    cert = certify_box(ts, g, box, Params(), polytope="hull", min_decay=asked, l2=False)
    assert not cert.certified and cert.decay_rate is not None and cert.decay_rate < asked
    # the ratio box of every parameter +-20 % has an unstable frozen vertex: rejected
    cert = certify_box(ts, g, load_box("all = 0.2"), Params(), polytope="box", l2=False)
    assert not cert.certified and cert.frozen_bound < 0


def test_cli_box_export_rechecks(tmp_path, designs, capsys):
    gfile = tmp_path / "g.json"
    save_gains(designs["full"], gfile)
    out = tmp_path / "robust.json"
    rc = main(["certify", str(gfile), "--box", MK, "--polytope", "hull", "--export", str(out)])
    text = capsys.readouterr().out
    assert rc == 0, text
    assert "decay rate, error loop" in text and "L2-gain bounds" in text
    data = json.loads(out.read_text())
    P, alpha = np.array(data["P"]), data["decay_rate"]
    assert alpha > 0.35
    for v in data["vertices"]:  # the exported P satisfies the LMI at every vertex
        A = np.array(v["A"])
        assert np.linalg.eigvalsh(A.T @ P + P @ A + 2 * alpha * P).max() < 0
    l2 = data["certificate"]["l2_gains"]
    assert l2["e_t:theta_l"]["f"] == 0 and l2["e_t:theta_l"]["d"] > 0
    assert np.linalg.eigvalsh(P).min() > 0
    # the equivalent fault's remainder: printed, exported, and its exported P re-checked
    # in numpy against the linear bounded-real block at every vertex
    assert any(line.split()[:1] == ["r_f"] for line in text.splitlines()), text
    g_x, P_x = l2["r_f"]["xr"], np.array(data["l2_P"]["r_f"]["xr"])
    assert data["outputs"][-1] == "r_f" and g_x > 0
    for v in data["vertices"]:
        A, B = np.array(v["A"]), np.array(v["Bxr"])
        C, D = np.array(v["Cr"]), np.array(v["Drxr"])
        M = np.block(
            [
                [A.T @ P_x + P_x @ A, P_x @ B, C.T],
                [B.T @ P_x, -g_x * np.eye(B.shape[1]), D.T],
                [C, D, -g_x * np.eye(1)],
            ]
        )
        assert np.linalg.eigvalsh((M + M.T) / 2).max() < 0
    # the ratio box of the shipped +-20 % file is rejected (exit 3); a bad spec is exit 2
    from ftc.resources import VALIDATION_DIR

    shipped = VALIDATION_DIR / "boxes" / "all_20pct.toml"
    assert main(["certify", str(gfile), "--box", str(shipped)]) == 3
    assert main(["certify", str(gfile), "--box", "bogus = 0.1"]) == 2
    assert "--box: unknown key 'bogus'" in capsys.readouterr().err
