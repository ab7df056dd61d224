"""The LMI design: certified, bounded, deterministic, and its failures are clean."""

from __future__ import annotations

import numpy as np
import pytest

from ftc import DesignError, FTCError
from ftc.cli import main
from ftc.control.gains import load_gains
from ftc.model.params import Params
from ftc.model.ts import build_ts_model
from ftc.synthesis import lmi
from ftc.synthesis.certificate import certify
from ftc.synthesis.design import design_gains, observer_split
from ftc.synthesis.error_system import build_error_system


@pytest.fixture(scope="module")
def full():
    ts = build_ts_model()
    return ts, design_gains(ts)


@pytest.fixture(scope="module")
def partial():
    ts = build_ts_model(outputs="partial")
    return ts, design_gains(ts)


def test_full_design_structure_and_bounds(full):
    ts, g = full
    np.testing.assert_array_equal(g.Kf, np.ones((2, 1, 1)))  # matched fault
    np.testing.assert_array_equal(g.KD, np.zeros((2, 1, 4)))
    np.testing.assert_array_equal(g.H_int, [[0.0, 0.0, 1.0, 0.0]])  # link angle
    np.testing.assert_allclose(g.T1, 0.5 * np.eye(4))
    np.testing.assert_allclose(g.G[0], g.T1 @ ts.B[0])  # (31)
    for k in range(2):  # (30) and (28) hold for the recovered matrices
        E = g.N[k] @ g.T2 - g.L[k]
        np.testing.assert_allclose(g.N[k], g.T1 @ ts.A[k] + E @ g.C, atol=1e-10)
    big = max(g.provenance["max_abs_gain"].values())
    assert big < 50
    prov = g.provenance
    assert prov["solver"] == "CLARABEL" and prov["method"] == "lmi"
    assert prov["lmi_max_eig"]["tracking"] < 0 and prov["lmi_max_eig"]["observer"] < 0
    assert {"cvxpy", "clarabel", "numpy"} <= set(prov["versions"])


def test_full_design_certified(full):
    ts, g = full
    cert = certify(ts, g, min_decay=0.5)
    assert cert.certified, cert.reason
    assert cert.tracking_decay >= 0.5 and cert.estimation_decay >= 1.0


def test_design_is_deterministic(full):
    ts, g = full
    g2 = design_gains(ts)
    for key in ("KP", "KI", "N", "L", "Phi"):
        np.testing.assert_array_equal(getattr(g, key), getattr(g2, key))


def test_matched_observer_structure(full, partial):
    ts, g = full
    # N_k = -sigma I up to the vertices' difference, Phi on the omega_m channel only
    np.testing.assert_allclose(g.N[0], -2.0 * np.eye(4) + 0.25 * (ts.A[0] - ts.A[1]), atol=1e-6)
    assert np.abs(g.Phi[0, 0, [0, 2, 3]]).max() < 1e-6
    assert (g.Gamma @ g.Phi[0] @ g.C @ g.G[0])[0, 0] == pytest.approx(100.0, rel=1e-4)
    ts_p, gp = partial
    assert (gp.Gamma @ gp.Phi[0] @ gp.C @ gp.G[0])[0, 0] >= 100.0 * (1 - 1e-6)


def test_eta_observer_design_certified():
    ts = build_ts_model()
    g = design_gains(ts, observer_design="eta")
    assert g.settings["observer_design"] == "eta"
    cert = certify(ts, g, min_decay=0.5)
    assert cert.certified and cert.estimation_decay >= 1.0


def test_observer_similarity_transform(full):
    """eta = e_f + Gamma Phi C e_s turns the estimation block into A_o,k - Lcal Ccal."""
    ts, g = full
    es = build_error_system(ts, g)
    n, p = 4, 1
    T = np.eye(n + p)
    T[n:, :n] = g.Gamma @ g.Phi[0] @ g.C
    E = g.N[0] @ g.T2 - g.L[0]
    Lcal = np.vstack([g.G[0] @ g.Gamma @ g.Phi[0] - E, g.sigma * g.Gamma @ g.Phi[0]])
    Ccal = np.hstack([g.C, np.zeros((4, 1))])
    for v, (_, _, k) in enumerate(es.index):
        Ao = np.block([[g.T1 @ ts.A[k], g.G[k]], [np.zeros((1, 5))]])
        M = es.A[v][es.estimation, es.estimation]
        np.testing.assert_allclose(T @ M @ np.linalg.inv(T), Ao - Lcal @ Ccal, atol=1e-9)


def test_partial_design_uses_the_d_term_on_theta_l(partial):
    ts, g = partial
    assert g.KP.shape == (2, 1, 3) and g.outputs == "partial"
    assert np.all(g.KD[:, :, :2] == 0) and np.all(g.KD[:, :, 2] != 0)
    np.testing.assert_allclose(g.T1, np.diag([0.5, 0.5, 0.5, 1.0]))
    cert = certify(ts, g, min_decay=0.5)
    assert cert.certified, cert.reason
    assert cert.estimation_decay >= 1.0
    assert cert.representation_residual < 1e-12


def test_partial_structural_is_infeasible_with_reason():
    with pytest.raises(DesignError, match="infeasible for every decay rate.*A\\[4,4\\] = 0"):
        design_gains(build_ts_model(outputs="partial"), partial="structural")


def test_altered_plant_still_certified():
    ts = build_ts_model(Params().scaled({"k": 0.5}))
    g = design_gains(ts, params=Params().scaled({"k": 0.5}))
    assert g.settings["params"]["k"] == pytest.approx(0.09)
    cert = certify(ts, g, min_decay=0.5)
    assert cert.certified, cert.reason
    assert cert.estimation_decay >= 1.0


def test_user_kd_certified():
    ts = build_ts_model()
    g = design_gains(ts, KD=[[0.0, 0.01, 0.0, 0.05]])
    np.testing.assert_allclose(g.KD[0], [[0.0, 0.01, 0.0, 0.05]])
    for der in ("model", "ideal"):
        cert = certify(ts, g, derivative=der, min_decay=0.5)
        assert cert.certified, (der, cert.reason)


def test_impossible_decay_fails_cleanly(capsys):
    with pytest.raises(DesignError, match="tracking LMI .* infeasible; lower --decay-tracking"):
        design_gains(build_ts_model(), decay_tracking=50.0)
    with pytest.raises(DesignError, match="observer LMI 2 .* infeasible; lower --fault-bandwidth"):
        design_gains(build_ts_model(), decay_observer=50.0)
    # the eta design reaches any observer rate with C = I4, but not with bounded gains
    with pytest.raises(DesignError, match="the design needs .* > max_gain"):
        design_gains(build_ts_model(), decay_observer=50.0, observer_design="eta")
    assert main(["design", "--decay-tracking", "50"]) == 3  # infeasible: EXIT_DESIGN
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("ftc design: error: tracking LMI")


def test_bad_settings_refused():
    ts = build_ts_model()
    with pytest.raises(FTCError, match="decay_tracking"):
        design_gains(ts, decay_tracking=-1)
    with pytest.raises(FTCError, match="integral channels"):
        design_gains(ts, H_int=np.eye(4)[:2])
    with pytest.raises(FTCError, match="max_gain"):
        design_gains(ts, max_gain=0.1)


def test_cli_design_writes_certified_file(tmp_path, capsys):
    out = tmp_path / "g.json"
    assert main(["design", "--outputs", "partial", "--out", str(out)]) == 0
    assert "verdict: certified" in capsys.readouterr().out
    g = load_gains(out)
    assert g.provenance["certificate"]["certified"] is True
    assert g.settings["outputs"] == "partial"
    assert main(["certify", str(out)]) == 0


def test_observer_split_and_helpers():
    T1, T2 = observer_split(np.eye(4)[:3])
    np.testing.assert_allclose(T1 + T2 @ np.eye(4)[:3], np.eye(4), atol=1e-14)
    assert lmi.asymmetry(np.array([[1.0, 2.0], [0.0, 1.0]])) > 0
    assert lmi.margin(np.eye(2) * 300) == pytest.approx(300 * lmi.MARGIN_REL)


def test_theorem1_reconstructed_goes_through_the_certificate():
    from ftc.synthesis.theorem1 import design_theorem1

    ts = build_ts_model()
    g = design_theorem1(ts)
    assert g.settings["method"] == "paper" and g.settings["sigma"] == 2.0
    assert g.provenance["lmi_max_eig"] < 0
    # like the printed gains: N close to -sigma I, Phi acting on omega_m only
    np.testing.assert_allclose(np.diag(g.N[0]), -2.0, atol=0.2)
    assert np.count_nonzero(np.abs(g.Phi[0]) > 1e-6) == 1
    cert = certify(ts, g)
    # stable and certified, but Theorem 1 asks for no decay rate: its integral mode is slow
    assert cert.certified, cert.reason
    assert 0 < cert.decay_rate < 0.05 and cert.estimation_decay > 1.0
    with pytest.raises(FTCError, match="square invertible C"):
        design_theorem1(build_ts_model(outputs="partial"))
