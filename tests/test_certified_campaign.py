"""Certified-box campaigns: the decay estimator against known signals, and the agreement
check of the box certificate against MuJoCo runs (consistent, and two contradictions).

References, none of them the code under test: exact exponentials and a scipy-integrated
(DOP853) linear system for the estimator; the frozen closed loop written out here from the
T-S model and the gains ((5), (7), (8) at vertex 1, coordinates ``(x, x_r, z, q, x_I)``,
not the certificate's error coordinates) and its numpy eigenvalues for whether a sample
is stable and how fast.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from ftc.cli import main
from ftc.config.box import load_box
from ftc.config.campaign import load_campaign
from ftc.model.params import Params
from ftc.model.ts import build_ts_model
from ftc.sim.decay import envelope, fit_decay

ROOT = Path(__file__).resolve().parents[1]


# --------------------------------------------------------------------------------------
# The estimator
# --------------------------------------------------------------------------------------


def test_fit_recovers_an_exact_exponential() -> None:
    t = np.linspace(0.0, 20.0, 2001)
    fit = fit_decay(t, -3.0 * np.exp(-0.7 * t), 2.0, 18.0)
    assert fit.rate == pytest.approx(0.7, rel=1e-10)
    assert fit.residual < 1e-9


def test_fit_of_a_damped_oscillation_is_within_two_percent() -> None:
    t = np.linspace(0.0, 30.0, 30001)
    y = np.exp(-0.4 * t) * np.cos(5.0 * t + 0.3)
    assert np.all(np.diff(envelope(y)) <= 0)
    assert fit_decay(t, y, 3.0, 25.0).rate == pytest.approx(0.4, rel=0.02)


def test_fit_recovers_the_slowest_mode_of_a_scipy_integrated_system() -> None:
    A = np.array([[-0.3, 4.0, 0.0], [-4.0, -0.3, 1.0], [0.0, 0.0, -2.0]])
    slowest = -np.linalg.eigvals(A).real.max()
    t = np.linspace(0.0, 30.0, 3001)
    sol = solve_ivp(lambda _t, x: A @ x, (0, 30), [0.0, 0.0, 1.0], method="DOP853",
                    t_eval=t, rtol=1e-11, atol=1e-14)  # fmt: skip
    e = np.linalg.norm(sol.y[:2], axis=0)
    assert fit_decay(t, e, 5.0, 25.0).rate == pytest.approx(slowest, rel=0.02)


# --------------------------------------------------------------------------------------
# The frozen loop, written out independently
# --------------------------------------------------------------------------------------


def frozen_loop(g, design, plant) -> np.ndarray:
    """The closed loop at vertex 1 with zero inputs, states ``(x, z, q, x_I)`` (the
    reference model, autonomous and fed by nothing, left out: it is at rest)."""
    A, B = design.A[0], design.B[0]
    Ap, Bp = plant.A[0], plant.B[0]
    C, T2, N, L, G = g.C, g.T2, g.N[0], g.L[0], g.G[0]
    GPhi = g.Gamma @ g.Phi[0]
    KP, KI, KD, Kf, H = g.KP[0], g.KI[0], g.KD[0], g.Kf[0], g.H_int
    n, p, nI = A.shape[0], B.shape[1], H.shape[0]
    E = np.eye(2 * n + p + nI)
    x, z, q, xI = E[:n], E[n : 2 * n], E[2 * n : 2 * n + p], E[2 * n + p :]
    y = C @ x
    xhat = z + T2 @ y
    ey = y - C @ xhat
    fhat = q + GPhi @ ey
    eyr = -y
    rhs = C @ (-A @ xhat - B @ fhat)  # model-based derivative of e_yr with x_r = 0
    v = np.linalg.solve(np.eye(p) + KD @ C @ B, KP @ eyr + KI @ xI - Kf @ fhat + KD @ rhs)
    return np.vstack([Ap @ x + Bp @ v, N @ z + G @ v + L @ y + G @ fhat,
                      g.sigma * GPhi @ ey, H @ eyr])  # fmt: skip


def slowest_rate(g, factors: dict[str, float]) -> float:
    M = frozen_loop(
        g, build_ts_model(Params(), "full"), build_ts_model(Params().scaled(factors), "full")
    )
    return float(-np.linalg.eigvals(M).real.max())


# --------------------------------------------------------------------------------------
# Campaigns
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def certified(tmp_path_factory) -> tuple[Path, float, object]:
    """The design gains' certificate over m, k +-20 %, exported as ``ftc certify`` does."""
    from ftc.suite.gains import GainsResolver
    from ftc.synthesis.certificate import model_for_gains
    from ftc.synthesis.robust import certify_box, export_payload

    cfg = load_campaign(ROOT / "validation/campaigns/certified_box.toml")
    g = GainsResolver()(cfg.base)
    box = load_box(str(ROOT / "validation/boxes/mk_20pct.toml"))
    cert = certify_box(model_for_gains(g), g, box, Params(), l2=False)
    assert cert.certified and cert.decay_rate is not None
    path = tmp_path_factory.mktemp("cert") / "mk.json"
    path.write_text(json.dumps(export_payload(cert)))
    return path, cert.decay_rate, g


def write_campaign(tmp: Path, cert_file: Path, box: str, inside: int, outside: int,
                   claim: float | None = None) -> Path:  # fmt: skip
    if claim is not None:
        data = json.loads(cert_file.read_text())
        data["decay_rate"] = claim
        cert_file = tmp / "claimed.json"
        cert_file.write_text(json.dumps(data))
    f = tmp / "c.toml"
    f.write_text(f"""
name = "cc_test"
base = "{ROOT / "validation/paper/c_fault_ftc_design.toml"}"
seed = 5
batch_size = 8
gains = ["design"]
[override]
duration = 20.0
record_every = 10
input = {{ type = "zero" }}
disturbance = {{ type = "none" }}
fault = [{{ type = "step", start = 1.0, value = 0.02 }}]
[certificate]
box = {box}
file = "{cert_file}"
inside = {inside}
outside = {outside}
fit_start = 4.0
fit_end = 16.0
[[criteria]]
metric = "track_max.theta_l"
max = 0.01
[record]
worst = 0
""")
    return f


def run_cli(f: Path, out: Path, capsys) -> tuple[int, str, dict]:
    code = main(["campaign", str(f), "--workers", "1", "--out", str(out), "--no-plots"])
    text = capsys.readouterr().out
    return code, text, json.loads((out / "summary.json").read_text())


def test_consistent_case_passes(tmp_path, capsys, certified) -> None:
    cert_file, alpha, g = certified
    f = write_campaign(tmp_path, cert_file, f'"{ROOT / "validation/boxes/mk_20pct.toml"}"', 2, 1)
    camp = load_campaign(f)
    for s in range(2):  # independent evidence that the certificate is right there
        assert slowest_rate(g, camp.sample(s).factors) >= alpha
    code, text, summ = run_cli(f, tmp_path / "out", capsys)
    c = summ["certificate"]
    assert code == 0 and summ["passed"] and c["consistent"]
    assert c["inside"]["agree"] == 2 and c["outside"]["runs"] == 1
    assert c["inside"]["slowest_decay"] >= 0.85 * alpha
    assert 0 < c["inside"]["largest_envelope_ratio"] < 1
    assert "consistent with the certificate" in text


def test_claimed_too_fast_rate_is_a_contradiction(tmp_path, capsys, certified) -> None:
    cert_file, alpha, g = certified
    box = f'"{ROOT / "validation/boxes/mk_20pct.toml"}"'
    f = write_campaign(tmp_path, cert_file, box, 1, 0, claim=5.0)
    camp = load_campaign(f)
    assert slowest_rate(g, camp.sample(0).factors) < 0.85 * 5.0  # the claim is false
    code, text, summ = run_cli(f, tmp_path / "out", capsys)
    (k,) = summ["certificate"]["inside"]["contradictions"]
    assert code == 1 and not summ["passed"]
    assert k["sample"] == 0 and set(k["factors"]) == {"m", "k"}
    assert "slower than certified 5.0000" in " ".join(k["reasons"])
    assert "CONTRADICTION: sample 0 (m x" in text


def test_unstable_sample_in_a_claimed_box_is_a_contradiction(tmp_path, capsys, certified) -> None:
    cert_file, alpha, g = certified
    f = write_campaign(tmp_path, cert_file, "{ k = [2.9, 3.1] }", 1, 0)
    camp = load_campaign(f)
    smp = camp.sample(0)
    assert slowest_rate(g, smp.factors) < 0  # its frozen loop is unstable
    code, text, summ = run_cli(f, tmp_path / "out", capsys)
    (k,) = summ["certificate"]["inside"]["contradictions"]
    assert code == 1 and k["sample"] == 0
    assert k["factors"]["k"] == pytest.approx(smp.factors["k"])
    assert "CONTRADICTION: sample 0 (k x" in text


def test_certificate_section_checks_the_excitation(tmp_path, certified) -> None:
    from ftc import FTCError

    cert_file, _, _ = certified
    f = write_campaign(tmp_path, cert_file, "{ k = 0.1 }", 1, 0)
    f.write_text(f.read_text().replace('input = { type = "zero" }', ""))
    with pytest.raises(FTCError, match="input.type must be 'zero'"):
        load_campaign(f)


@pytest.mark.parametrize(
    ("extra", "needle"),
    [
        ("controller = { period = 0.005 }", "control period or a delay"),
        ("controller = { measurement_delay = 2 }", "control period or a delay"),
        ('sensor_fault = [{ type = "bias", channel = "theta_l", value = 0.01 }]',
         "no [[sensor_fault]]"),
    ],
)
def test_certificate_section_refuses_what_the_certificate_does_not_cover(
    tmp_path, certified, extra: str, needle: str
) -> None:
    """A control period, a delay or a sensor fault is outside the continuous certificate
    the section compares against: refused when the campaign is read, before any run."""
    from ftc import FTCError

    cert_file, _, _ = certified
    f = write_campaign(tmp_path, cert_file, "{ k = 0.1 }", 1, 0)
    f.write_text(f.read_text().replace("[certificate]", f"{extra}\n[certificate]"))
    with pytest.raises(FTCError, match=re.escape(needle)):
        load_campaign(f)
