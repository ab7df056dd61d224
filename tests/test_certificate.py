"""The certificate: it rejects the paper's gains, accepts a design, and its numbers can be
re-derived from the exported matrices with numpy and scipy alone (no solver involved)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.linalg import expm

from ftc.cli import main
from ftc.control.gains import paper_gains, save_gains
from ftc.model.ts import build_ts_model, printed_ts_model
from ftc.synthesis.certificate import certify, check_lyapunov, export_payload
from ftc.synthesis.design import design_gains
from ftc.synthesis.error_system import (
    blended_matrix,
    build_error_system,
    representation_residual,
    vertex_sum,
)


def reference_vertex(ts, g, i, j, k, printed_observer):
    """The error matrix of vertex (i, j, k) written out from (5)-(8), independently of
    ftc.synthesis (model-based derivative; Phi_k with N_k, F_k when Phi is common)."""
    A, B, C = ts.A[i], ts.B[i], g.C
    Di = np.linalg.inv(np.eye(1) + g.KD[j] @ C @ ts.B[j])
    F = (ts.B if printed_observer else g.G)[k]
    N = g.N[k]
    lo = k if np.all(g.Phi == g.Phi[0]) else i
    Nl, Fl = g.N[lo], (ts.B if printed_observer else g.G)[lo]
    GPC = g.Gamma @ g.Phi[k] @ C
    nI = g.H_int.shape[0]
    z = np.zeros
    return np.block(
        [
            [
                A - B @ Di @ (g.KP[j] @ C + g.KD[j] @ C @ A),
                -B @ Di @ g.KI[j],
                -B @ Di @ g.KD[j] @ C @ A,
                -B @ Di @ (g.Kf[j] + g.KD[j] @ C @ ts.B[j]),
            ],
            [g.H_int @ C, z((nI, nI)), z((nI, 4)), z((nI, 1))],
            [z((4, 4)), z((4, nI)), N, F],
            [z((1, 4)), z((1, nI)), -GPC @ (Nl + g.sigma * np.eye(4)), -GPC @ Fl],
        ]
    )


@pytest.fixture(scope="module")
def design_full():
    ts = build_ts_model()
    g = design_gains(ts)
    return ts, g, certify(ts, g)


def test_paper_gains_not_certified_printed_model(tmp_path):
    ts, g = printed_ts_model(), paper_gains()
    cert = certify(ts, g, observer="printed")
    assert not cert.certified
    assert cert.decay_rate is None and cert.P is None
    assert "(1,1,1)" in cert.reason and "+1.481e-04" in cert.reason
    # the export, read back and checked with numpy alone
    path = tmp_path / "paper.json"
    path.write_text(json.dumps(export_payload(cert)))
    data = json.loads(path.read_text())
    assert data["index_base"] == 0 and len(data["state_order"]) == 10
    slow = {
        tuple(v["index"]): np.linalg.eigvals(np.array(v["A"])).real.max() for v in data["vertices"]
    }
    assert len(slow) == 8
    assert slow[(0, 0, 0)] == pytest.approx(1.4807e-4, abs=2e-8)
    assert max(slow[(1, j, k)] for j in (0, 1) for k in (0, 1)) < -3.1e-4
    # the exported matrix is the one written out independently from (5)-(8)
    for v in data["vertices"]:
        i, j, k = v["index"]
        ref = reference_vertex(ts, g, i, j, k, printed_observer=True)
        np.testing.assert_allclose(np.array(v["A"]), ref, rtol=1e-12, atol=1e-12)


def test_paper_gains_table1_model_eigenvalue():
    cert = certify(build_ts_model(), paper_gains())
    assert not cert.certified
    assert cert.slowest.real.max() == pytest.approx(1.686e-4, abs=1e-7)
    # the observer loop on its own is fine: the culprit is the tracking loop
    assert cert.tracking_decay is None and cert.estimation_decay > 1.9


def test_cli_certify_paper(capsys, tmp_path):
    out = tmp_path / "v.json"
    rc = main(["certify", "paper", "--observer", "printed", "--export", str(out)])
    text = capsys.readouterr().out
    assert rc == 3  # not certified (ftc.errors.EXIT_DESIGN)
    assert "not certified" in text and "+1.4807e-04" in text
    assert out.exists()


def test_design_certified_and_export_rechecked(design_full, tmp_path):
    ts, g, cert = design_full
    assert cert.certified, cert.reason
    assert cert.decay_rate >= 0.5
    assert cert.tracking_decay >= 0.5 and cert.estimation_decay >= 1.0
    assert cert.representation_residual < 1e-12
    path = tmp_path / "design.json"
    path.write_text(json.dumps(export_payload(cert)))
    data = json.loads(path.read_text())
    A = np.array([v["A"] for v in data["vertices"]])
    P = np.array(data["P"])
    alpha = data["decay_rate"]
    # eigenvalues recomputed from the file agree with the certificate's
    for v, a in enumerate(A):
        lam = np.linalg.eigvals(a)
        assert lam.real.max() == pytest.approx(cert.slowest[v].real, abs=1e-9)
        assert lam.real.max() <= -alpha
    # P re-checked with numpy only: symmetric, I <= P <= kappa I, the LMI at every vertex
    assert np.allclose(P, P.T, atol=1e-10 * np.abs(P).max())
    ev = np.linalg.eigvalsh(P)
    assert ev[0] >= 1 - 1e-6 and ev[-1] <= cert.kappa * (1 + 1e-6)
    for a in A:
        assert np.linalg.eigvalsh(a.T @ P + P @ a + 2 * alpha * P)[-1] < 0


def test_design_decays_in_direct_simulation(design_full):
    """Piecewise-constant memberships, each interval integrated exactly by expm of the
    blended matrix (5)-(8): V = z' P z decays at least at 2 alpha, whatever the switching."""
    ts, g, cert = design_full
    P, alpha = cert.P, cert.decay_rate
    rng = np.random.default_rng(1)
    z = rng.standard_normal(P.shape[0])
    V0 = z @ P @ z
    t, dt = 0.0, 0.25
    for _ in range(40):
        mu1 = rng.uniform()
        M = blended_matrix(ts, g, np.array([mu1, 1 - mu1]))
        z = expm(M * dt) @ z
        t += dt
        assert z @ P @ z <= V0 * np.exp(-2 * alpha * t) * (1 + 1e-9)
    # and at each vertex, the transition matrix obeys the certified envelope
    cond = np.linalg.cond(P)
    for a in cert.system.A:
        for tt in (1.0, 5.0, 10.0):
            assert np.linalg.norm(expm(a * tt), 2) <= np.sqrt(cond) * np.exp(-alpha * tt)


def test_vertex_sum_is_the_blended_loop(design_full):
    ts, g, cert = design_full
    for mu1 in (0.0, 0.3, 0.77, 1.0):
        mu = np.array([mu1, 1 - mu1])
        np.testing.assert_allclose(
            vertex_sum(cert.system, mu), blended_matrix(ts, g, mu), atol=1e-12
        )
    # the paper's gains have a vertex-dependent K_D: the D term's loop is rational in mu
    es = build_error_system(printed_ts_model(), paper_gains())
    assert 1e-6 < representation_residual(printed_ts_model(), paper_gains(), es) < 1e-3


def test_check_lyapunov_rejects_bad_p(design_full):
    _, _, cert = design_full
    ok, _ = check_lyapunov(cert.system.A, cert.P, cert.decay_rate)
    assert ok
    bad = cert.P.copy()
    bad[0, 1] += 1.0  # asymmetric
    assert not check_lyapunov(cert.system.A, bad, cert.decay_rate)[0]
    assert not check_lyapunov(cert.system.A, cert.P, 10.0)[0]  # too fast a rate


def test_ideal_derivative_and_printed_observer_variants(design_full):
    ts, g, _ = design_full
    for obs in ("corrected", "printed"):
        for der in ("model", "ideal"):
            es = build_error_system(ts, g, obs, der)
            assert es.is_block_triangular()
    # with K_D = 0 the two derivative variants are the same loop
    a = build_error_system(ts, g, derivative="model").A
    b = build_error_system(ts, g, derivative="ideal").A
    np.testing.assert_allclose(a, b, atol=1e-12)
    # the printed observer feeds f into e_s through T1 B - B (its bias, (27))
    es = build_error_system(ts, g, "printed")
    np.testing.assert_allclose(es.Bf[0, 5:9, 0], (g.T1 @ ts.B[0] - ts.B[0])[:, 0])


def test_cli_certify_design_file(design_full, tmp_path, capsys):
    _, g, _ = design_full
    path = tmp_path / "g.json"
    save_gains(g, path)
    assert main(["certify", str(path)]) == 0
    assert "verdict: certified" in capsys.readouterr().out
