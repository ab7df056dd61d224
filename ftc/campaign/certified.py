"""Certified-box campaigns: the box certificate against MuJoCo runs inside and outside it.

A campaign with a ``[certificate]`` section (:class:`ftc.config.campaign.CertifiedSpec`,
schema in ``docs/campaigns.md``) names a box; :func:`obtain_certificate` computes its
robust certificate once in the client (:func:`ftc.synthesis.robust.certify_box`) or reads it
from an ``ftc certify --box --export`` file: the certified decay rate ``alpha`` of the error
loop ``zeta = (e_t, x_I, e_s, e_f)`` and its Lyapunov matrix ``P``. The base scenario starts
at rest and its only excitation is one step fault of size ``df`` at ``t0``; the fault is
matched (it enters no vertex of the error loop) and the other exogenous inputs (``x_r, u,
d, fdot``) are zero after ``t0``, so the step is an initial condition
``zeta(t0+) = (0, 0, 0, df)``, ``V0 = P_ff df^2``, and the loop is autonomous after it.

Each run's tracking error ``e = C (x_r - x)`` (all measured outputs, Euclidean norm) gives
(:func:`decay_metrics`, definitions in :mod:`ftc.sim.decay`):

* ``decay_rate``: the measured envelope decay rate over ``[t0 + fit_start, fit_end]``;
* ``envelope_ratio``: ``max_t ||e(t)|| / (g_e sqrt(V0) e^{-alpha (t - t0)})``, the measured
  error against the certificate's peak bound (``g_e = sqrt(lambda_max(M P^-1 M^T))``),
  at most 1 when the certificate holds;
* ``fault_eq_est_rms_bound``: the certificate's bound on ``fault_eq_est_rms`` (RMS of
  ``f_eq - fhat`` over the evaluation window), :func:`fault_eq_gain`, and
  ``fault_eq_bound_ratio`` = measured / bound.

Verdict (:func:`judge`): a run *agrees* with the certificate when it completed (not
diverged, no error), ``decay_rate >= (1 - rate_tolerance) alpha`` and ``envelope_ratio <=
1 + bound_tolerance``. Inside the box every run must agree: one that does not is a
contradiction, named with its sample and factors, and fails the campaign. Outside, the
share that agrees (with its Clopper-Pearson interval, also per scale bin) measures the
certificate's conservatism.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ftc import FTCError
from ftc.campaign.statistics import CONFIDENCE, clopper_pearson
from ftc.config.campaign import Campaign
from ftc.config.scenario import Scenario
from ftc.control.gains import Gains
from ftc.sim.decay import envelope_bound, fit_decay, peak_gain, rms_bound

#: Memberships at which the gain of ``f_eq - fhat`` is evaluated (:func:`fault_eq_gain`).
MU_GRID = ((1.0, 0.0), (0.5, 0.5), (0.0, 1.0))


@dataclass(frozen=True)
class BoxCertificate:
    """What a certified-box campaign needs of the certificate."""

    alpha: float
    P: np.ndarray
    source: str
    summary: dict[str, Any]


@dataclass(frozen=True)
class DecaySpec:
    """What a worker needs to measure one batch's decay (plain numbers, picklable)."""

    t0: float
    fit_start: float
    fit_end: float
    floor: float
    alpha: float
    V0: float
    gain_e: float
    #: per unit of the batch: the gain of ``f_eq - fhat`` (:func:`fault_eq_gain`)
    gain_eq: tuple[float, ...]


def certificate_digest(cert: BoxCertificate) -> str:
    """SHA-256 of the certified rate and Lyapunov matrix (part of the fingerprint)."""
    import hashlib
    import json

    scale = max(1.0, float(np.abs(cert.P).max()))
    blob = json.dumps({"alpha": round(cert.alpha, 9), "P": (cert.P / scale).round(8).tolist()})
    return hashlib.sha256(blob.encode()).hexdigest()


def _read_certificate(path: str, n_state: int) -> BoxCertificate:
    from ftc.files.reading import read_json

    data = read_json(path, "certificate file")
    where = f"certificate.file {path}"
    if not isinstance(data, dict):
        raise FTCError(f"{where}: expected a JSON object (ftc certify --box --export)")
    alpha = data.get("decay_rate")
    if isinstance(alpha, bool) or not isinstance(alpha, int | float) or not alpha > 0:
        raise FTCError(f"{where}: 'decay_rate' must be a positive number, got {alpha!r}")
    try:
        P = np.array(data.get("P"), dtype=float)
    except (TypeError, ValueError):
        raise FTCError(f"{where}: 'P' must be a square matrix of numbers") from None
    if P.shape != (n_state, n_state) or not np.isfinite(P).all():
        raise FTCError(f"{where}: 'P' must be a finite {n_state} x {n_state} matrix")
    if np.abs(P - P.T).max() > 1e-9 * max(1.0, float(np.abs(P).max())):
        raise FTCError(f"{where}: 'P' is not symmetric")
    if np.linalg.eigvalsh(P).min() <= 0:
        raise FTCError(f"{where}: 'P' is not positive definite")
    summ = data.get("certificate")
    return BoxCertificate(float(alpha), P, path, dict(summ) if isinstance(summ, dict) else {})


def obtain_certificate(camp: Campaign, gains: Gains) -> BoxCertificate:
    """The box certificate of ``gains``: read from ``certificate.file`` or computed (exit 3
    when the box is not certified: there is nothing to check against)."""
    from ftc.errors import DesignError
    from ftc.suite.batch import design_model
    from ftc.synthesis.certificate import KAPPA
    from ftc.synthesis.robust import certify_box

    spec = camp.certificate
    if spec is None:
        raise FTCError("not a certified-box campaign (no [certificate] section)")
    n_state = 2 * gains.C.shape[1] + gains.H_int.shape[0] + 1
    if spec.file is not None:
        return _read_certificate(spec.file, n_state)
    s = camp.scenario_of(camp.sample(0), 0)
    cert = certify_box(
        design_model(s, gains),
        gains,
        spec.box,
        camp.base.params,
        polytope=spec.polytope,
        observer=s.controller.observer,
        kappa=spec.kappa or KAPPA,
        l2=False,
    )
    if not cert.certified or cert.decay_rate is None or cert.P is None:
        raise DesignError(f"certificate: box {spec.box.label()} is not certified: {cert.reason}")
    return BoxCertificate(cert.decay_rate, cert.P, "computed", cert.summary())


def _state_rows(gains: Gains) -> tuple[int, int]:
    """(n, index of e_f) in ``zeta = (e_t, x_I, e_s, e_f)``."""
    n = gains.C.shape[1]
    return n, 2 * n + gains.H_int.shape[0]


def fault_eq_gain(s: Scenario, gains: Gains, P: np.ndarray) -> float:
    """Largest ``sqrt(c P^-1 c^T)`` over :data:`MU_GRID` for ``f_eq - fhat = c zeta``.

    With ``x_r = u = d = 0``: ``x = -e_t``, ``B_p u_act = x' - A_p x = -A_et zeta + A_p
    e_t`` (``A_et`` the ``e_t`` rows of the error loop) and ``f_eq - fhat = D x + (b - 1)
    u_act + e_f`` (``D, b`` of :func:`ftc.suite.batch.fault_map`). The row ``c`` depends
    on the memberships through the blended gains; it is evaluated on a grid, not over
    every vertex combination (these runs keep ``|theta_l|`` near 0, ``mu_1`` near 1).
    """
    from ftc.suite.batch import design_model, fault_map
    from ftc.synthesis.robust import blended_loop, plant_from_ratios, ratios

    ts = design_model(s, gains)
    (D,), (b,) = fault_map([s], [ts])
    n, i_f = _state_rows(gains)
    nz = P.shape[0]
    Et = np.zeros((n, nz))
    Et[:, :n] = np.eye(n)
    r = ratios(s.params)
    worst = 0.0
    for mu in MU_GRID:
        A = blended_loop(ts, gains, r, np.array(mu), s.controller.observer)["A"]
        Ap, Bp = plant_from_ratios(r, mu[0] * ts.hi + mu[1] * ts.lo)
        u_act = np.linalg.pinv(Bp) @ (Ap @ Et - A[:n])
        c = -D[None, :] @ Et + (b - 1.0) * u_act
        c[0, i_f] += 1.0
        worst = max(worst, peak_gain(c, P))
    return worst


def decay_spec(
    camp: Campaign, cert: BoxCertificate, gains: Gains, scen: list[Scenario]
) -> DecaySpec:
    """The :class:`DecaySpec` of a batch of scenarios."""
    spec = camp.certificate
    assert spec is not None
    base = camp.base
    fault = base.faults[0]
    n, i_f = _state_rows(gains)
    M = np.zeros((gains.C.shape[0], cert.P.shape[0]))
    M[:, :n] = gains.C
    return DecaySpec(
        t0=fault.start,
        fit_start=fault.start + spec.fit_start,
        fit_end=spec.fit_end if spec.fit_end is not None else base.duration - 5.0,
        floor=spec.floor,
        alpha=cert.alpha,
        V0=float(cert.P[i_f, i_f]) * fault.get("value") ** 2,
        gain_e=peak_gain(M, cert.P),
        gain_eq=tuple(fault_eq_gain(s, gains, cert.P) for s in scen),
    )


def decay_metrics(
    spec: DecaySpec, b: int, traj: dict[str, np.ndarray], C: np.ndarray, s: Scenario,
    metrics: dict[str, float],
) -> dict[str, float]:  # fmt: skip
    """The :data:`DECAY_METRICS` of run ``b`` of a recorded batch (module docstring)."""
    from ftc.sim.trajectory import STATE

    t = traj["t"][b]
    x = np.stack([traj[k][b] for k in STATE], axis=-1)
    xr = np.stack([traj[f"ref_{k}"][b] for k in STATE], axis=-1)
    e = np.linalg.norm((xr - x) @ C.T, axis=-1)
    peak = float(np.nanmax(e)) if np.isfinite(e).any() else math.nan
    fit = fit_decay(t, e, spec.fit_start, spec.fit_end, spec.floor * peak)
    after = t >= spec.t0
    bound = envelope_bound(t[after], spec.t0, spec.V0, spec.gain_e, spec.alpha)
    with np.errstate(invalid="ignore"):
        ratio = float(np.nanmax(e[after] / bound)) if after.any() else math.nan
    eq_bound = rms_bound(
        spec.t0, max(s.window_start, spec.t0), s.duration, spec.V0, spec.gain_eq[b], spec.alpha
    )
    measured = metrics.get("fault_eq_est_rms", math.nan)
    return {
        "decay_rate": fit.rate,
        "decay_fit_residual": fit.residual,
        "envelope_ratio": ratio,
        "fault_eq_est_rms_bound": eq_bound,
        "fault_eq_bound_ratio": measured / eq_bound if eq_bound > 0 else math.nan,
    }


def _reasons(row: dict[str, Any], alpha: float, rtol: float, btol: float) -> list[str]:
    """Why a run does not agree with the certificate (empty: it agrees)."""
    if row.get("error"):
        return [f"error: {row['error']}"]
    if row.get("diverged"):
        return [f"diverged at {row.get('diverged_at')} s"]
    m = row.get("metrics") or {}
    out = []
    rate, ratio = m.get("decay_rate"), m.get("envelope_ratio")
    if rate is None or not math.isfinite(rate):
        out.append("no decay measurable")
    elif rate < (1 - rtol) * alpha:
        out.append(
            f"measured decay {rate:.4f} 1/s slower than certified {alpha:.4f} 1/s "
            f"(tolerance {100 * rtol:g} %)"
        )
    if ratio is not None and math.isfinite(ratio) and ratio > 1 + btol:
        out.append(f"tracking error {ratio:.3g} x the certificate's envelope bound")
    return out


def judge(camp: Campaign, cert: BoxCertificate, rows: list[dict[str, Any]]) -> dict[str, Any]:
    """The ``certificate`` part of ``summary.json`` (module docstring)."""
    spec = camp.certificate
    assert spec is not None
    inside: list[dict[str, Any]] = []
    outside: list[dict[str, Any]] = []
    for row in sorted(rows, key=lambda r: r["unit"]):
        smp = camp.sample(int(row["sample"]))
        reasons = _reasons(row, cert.alpha, spec.rate_tolerance, spec.bound_tolerance)
        m = row.get("metrics") or {}
        entry = {
            "sample": int(row["sample"]),
            "scale": smp.scale,
            "factors": row.get("factors"),
            "decay_rate": m.get("decay_rate"),
            "envelope_ratio": m.get("envelope_ratio"),
            "fault_eq_bound_ratio": m.get("fault_eq_bound_ratio"),
            "agrees": not reasons,
            "reasons": reasons,
        }
        (inside if smp.region == "inside" else outside).append(entry)

    def rate(entries: list[dict[str, Any]]) -> dict[str, Any]:
        k, n = sum(e["agrees"] for e in entries), len(entries)
        lo, hi = clopper_pearson(k, n, CONFIDENCE)
        return {"runs": n, "agree": k, "rate": k / n if n else math.nan, "lower": lo, "upper": hi}

    edges = np.linspace(1.0, spec.shell, 5)
    bins = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        sel = [e for e in outside if e["scale"] is not None and a < e["scale"] <= b + 1e-12]
        bins.append({"scale": [float(a), float(b)], **rate(sel)})

    def stat(entries: list[dict[str, Any]], key: str, fn: Any) -> float | None:
        v = [e[key] for e in entries if e[key] is not None and math.isfinite(e[key])]
        return float(fn(v)) if v else None

    contradictions = [
        {k: e[k] for k in ("sample", "factors", "decay_rate", "envelope_ratio", "reasons")}
        for e in inside
        if not e["agrees"]
    ]
    return {
        "source": cert.source,
        "box": spec.box.to_json(),
        "decay_rate": cert.alpha,
        "rate_tolerance": spec.rate_tolerance,
        "bound_tolerance": spec.bound_tolerance,
        "inside": {
            **rate(inside),
            "slowest_decay": stat(inside, "decay_rate", min),
            "largest_envelope_ratio": stat(inside, "envelope_ratio", max),
            "largest_fault_eq_bound_ratio": stat(inside, "fault_eq_bound_ratio", max),
            "contradictions": contradictions,
        },
        "outside": {
            **rate(outside),
            "shell": spec.shell,
            "by_scale": bins,
            "slowest_decay": stat(outside, "decay_rate", min),
        },  # fmt: skip
        "consistent": not contradictions,
        "certificate": cert.summary,
    }


def print_agreement(c: dict[str, Any]) -> None:
    """The certificate's part of the printed verdict table (:func:`judge`'s dictionary)."""
    from ftc.campaign.statistics import format_rate

    def fmt(v: float | None, spec: str = ".4f") -> str:
        return "nan" if v is None else format(v, spec)

    ins, out = c["inside"], c["outside"]
    print(
        f"\ncertificate ({c['source']}): decay rate {c['decay_rate']:.4f} 1/s over "
        f"{c['box']['description'] or 'the box'}; a run agrees when it completes, decays at "
        f">= {100 * (1 - c['rate_tolerance']):g} % of it and stays within "
        f"{1 + c['bound_tolerance']:g} x the envelope bound"
    )
    print(f"{'region':<10} {'runs':>5} {'agree':>6}  {'rate (95 % CI)':<22} {'slowest decay':>14}")
    for name, r in (("inside", ins), ("outside", out)):
        print(
            f"{name:<10} {r['runs']:>5} {r['agree']:>6}  {format_rate(r['agree'], r['runs']):<22} "
            f"{fmt(r['slowest_decay']):>14}"
        )
    for b in out["by_scale"]:
        lo, hi = b["scale"]
        print(f"  scale ({lo:.2f}, {hi:.2f}] {b['runs']:>5} {b['agree']:>6}  "
              f"{format_rate(b['agree'], b['runs'])}")  # fmt: skip
    print(
        f"inside: largest envelope ratio {fmt(ins['largest_envelope_ratio'], '.3g')}, "
        f"largest fault_eq_est_rms / bound {fmt(ins['largest_fault_eq_bound_ratio'], '.3g')}"
    )
    for k in ins["contradictions"]:
        factors = ", ".join(f"{n} x{v:.4g}" for n, v in (k["factors"] or {}).items())
        print(f"CONTRADICTION: sample {k['sample']} ({factors}): {'; '.join(k['reasons'])}")
    print(
        "verdict: "
        + (
            "consistent with the certificate"
            if c["consistent"]
            else f"{len(ins['contradictions'])} contradiction(s) inside the certified box"
        )
    )
