"""Robust design: observer (7) and PID-FTTC gains (8) certified over a box of plants.

Output-feedback synthesis over a box is not convex: the whole loop of
:mod:`ftc.synthesis.robust` is bilinear in the Lyapunov matrix and the gains, and off the
design model it is no longer block triangular. The method (``docs/design.md``, "Robust
design") uses the one part that is convex and sound, and certifies the rest:

1. **Tracking gains over the polytope (convex).** The tracking block of the loop off the
   design model is ``A_p,c,i - B_p,c Kcal_j`` (full outputs, ``K_D = 0``; partial outputs
   with ``omega_l`` realised by the D term on theta_l, whose model derivative ``omega_l``
   is the same for every plant, so ``Delta = I`` and the state gain is exact), affine in
   the plant. The state-feedback LMI of :func:`ftc.synthesis.design.state_feedback_lmi` is
   written at every point ``c`` of the ratio polytope
   (:func:`ftc.synthesis.robust.ratio_polytope`) times the plant label ``i`` times the
   controller label ``j``, with one ``X`` (quadratic stabilisation of the tracking block
   over the whole box): :func:`design_tracking_box`.
2. **Observer on the design model.** The estimation block's diagonal, ``N_k`` (30), does
   not see the plant (:mod:`ftc.synthesis.robust`, ``e_s' = N e_s + ...``); the observer
   LMIs of :func:`ftc.synthesis.design.design_gains` are kept as they are.
3. **Certify and retune.** The coupled loop (the model error feeds ``e_t`` into ``e_s`` and
   ``e_f``) is certified by :func:`ftc.synthesis.robust.certify_box` over the polytope times
   the membership vertices (common ``P``, re-checked in numpy). The tracking decay asked of
   step 1 is raised along :data:`TRACKING_FACTORS` until the certified decay rate reaches
   the target together with the observer's along :data:`OBSERVER_FACTORS` and its
   ``sigma`` along :data:`SIGMA_FACTORS` (the coupling through the model error costs decay
   rate on both sides; the matched observer puts ``N_k`` as close to ``-sigma I`` as it can,
   so a larger ``sigma`` is a faster state estimate, which the D term on the unmeasured
   ``omega_l`` needs off the model); the first certified design is kept. Every candidate
   but the last is screened: one feasibility check of the decay LMI at the target rate,
   bisected only when it holds (a rejected one is reported "< target"). A tracking LMI
   that is infeasible ends the search (asking more cannot help); an observer LMI that is
   infeasible keeps the last feasible observer decay.
4. **Largest box.** When no candidate reaches the target on the box, the box is scaled
   (:meth:`ftc.config.box.ParamBox.scaled`) and the largest certified scale found by
   bisection (in :func:`design_box`), with the constraint that binds at the next step.

Departures from the paper: the paper designs on the nominal model only; here the controller
gains ``Kcal_j = Y_j X^-1`` of both rules share one ``X`` over every plant of the polytope
and every plant rule; nothing of Theorem 1 is used.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Any

import cvxpy as cp
import numpy as np

from ftc import DesignError, FTCError
from ftc.config.box import ParamBox
from ftc.control.gains import Gains
from ftc.model.params import Params
from ftc.model.ts import TSModel
from ftc.synthesis import lmi, lmi_direct
from ftc.synthesis.assemble import gain_sizes
from ftc.synthesis.certificate import KAPPA
from ftc.synthesis.design import (
    DEFAULTS,
    REG,
    _measured_split,
    default_h_int,
    derivative_rows,
    design_gains,
)
from ftc.synthesis.robust import (
    RatioPolytope,
    RobustCertificate,
    add_l2,
    certify_box,
    plant_from_ratios,
    ratio_polytope,
)

#: The retuning schedule, raised together: tracking decay asked of the box LMI (multiples
#: of the target decay rate), observer decay and the observer's sigma (multiples of the
#: requested ones).
TRACKING_FACTORS = (1.2, 2.0, 2.8)
OBSERVER_FACTORS = (1.0, 1.25, 1.5)
SIGMA_FACTORS = (1.0, 5.0, 10.0)

#: Default target: the tracking decay rate the box must certify [1/s].
TARGET_DECAY = 0.3

#: Bisection steps on the box scale when the target is not met on the whole box.
SCALE_STEPS = 6


def polytope_plants(ts: TSModel, pt: RatioPolytope) -> tuple[np.ndarray, np.ndarray]:
    """Plant vertices ``A_p(r_c, xi_i)``, ``B_p(r_c)`` at every polytope point and rule,
    shape ``(P * h, n, n)`` and ``(P * h, n, p)`` (point-major)."""
    xis = (ts.hi, ts.lo)
    A, B = [], []
    for r in pt.points:
        for xi in xis:
            a, b = plant_from_ratios(r, xi)
            A.append(a)
            B.append(b)
    return np.array(A), np.array(B)


def design_tracking_box(
    ts: TSModel, pt: RatioPolytope, H_int: np.ndarray, decay: float, kappa: float
) -> dict[str, Any]:
    """Tracking LMI over the polytope: ``KP``, ``KI``, ``KD`` (each ``(h, p, .)``), info.

    ``He(Acal_{c,i} X - Bcal_c Y_j) + 2 decay X <= -eps I`` for every polytope point
    ``c``, plant rule ``i`` and controller rule ``j``; ``I <= X <= kappa I``;
    ``[[rho I, Y_j], [Y_j^T, X]] >= 0``; minimise ``rho + REG tr(X)/n``. ``Acal = [[A_p,
    0], [H_int C, 0]]``, ``Bcal = [B_p; 0]``. Partial outputs: the ``omega_l`` column of the
    state gain is realised by the D term on the outputs whose model derivative is
    input-free and the same for every plant (:func:`ftc.synthesis.design.derivative_rows`).
    The recovered gains are re-checked in numpy against the plant's tracking block.
    """
    C = ts.C
    h, n, p = ts.B.shape
    m = C.shape[0]
    nI = H_int.shape[0]
    meas, unmeas = _measured_split(C)
    Ap, Bp = polytope_plants(ts, pt)
    Acal = np.array(
        [np.block([[a, np.zeros((n, nI))], [H_int @ C, np.zeros((nI, nI))]]) for a in Ap]
    )
    Bcal = np.array([np.vstack([b, np.zeros((nI, p))]) for b in Bp])
    eps = lmi.margin(*Acal, *Bcal)
    what = (
        f"box tracking LMI (decay {decay:.3g} 1/s, {Acal.shape[0]} plants x {h} controller rules)"
    )

    def recheck(Xv: np.ndarray, Ys: list[np.ndarray]) -> tuple[list[np.ndarray], float]:
        Kcal = [Yj @ np.linalg.inv(Xv) for Yj in Ys]
        worst = max(
            lmi.max_eig_sym((a - b @ K) @ Xv + Xv @ (a - b @ K).T + 2 * decay * Xv)
            for a, b in zip(Acal, Bcal, strict=True)
            for K in Kcal
        )
        return Kcal, worst if lmi.min_eig_sym(Xv) > 0 else np.inf

    t0 = time.perf_counter()
    direct = lmi_direct.state_feedback_box(Acal, Bcal, h, decay, kappa, eps, REG)
    worst = np.inf
    if direct is not None:
        Xv, Ys, rho_v = direct
        info = lmi.SolveInfo("optimal", time.perf_counter() - t0, None, None)
        Kcal, worst = recheck(Xv, Ys)
    if worst >= 0:  # no re-checked direct solution: cvxpy, also for its diagnosis
        Xv, Ys, rho_v, info = _tracking_cvxpy(Acal, Bcal, h, decay, kappa, eps, what)
        Kcal, worst = recheck(Xv, Ys)
    if worst >= 0:
        raise DesignError(f"{what} fails the numpy re-check (max eig {worst:.2e})")
    Cp = np.linalg.pinv(C)
    KP, KD = [], []
    rows = derivative_rows(ts)
    CA = C @ ts.A[0]
    for Kc in Kcal:
        Ks = Kc[:, :n]
        Kd = np.zeros((p, m))
        if unmeas.size:
            if rows.size == 0 or np.linalg.matrix_rank(CA[np.ix_(rows, unmeas)]) < unmeas.size:
                raise DesignError(
                    "partial-output box design: the unmeasured states are not reached by the "
                    "model derivative of any output; use --outputs full"
                )
            Kd[:, rows] = np.linalg.lstsq(CA[np.ix_(rows, unmeas)].T, Ks[:, unmeas].T, rcond=None)[
                0
            ].T
        KP.append((Ks - Kd @ CA) @ Cp)
        KD.append(Kd)
    # numpy re-check: K_P C + K_D C A_m equals the state gain (C A_m's derivative rows are
    # plant-independent, C B = 0 on them, so Delta = I at every plant)
    err = max(
        float(np.abs(KP[j] @ C + KD[j] @ C @ ts.A[i] - Kcal[j][:, :n]).max())
        for i in range(h)
        for j in range(h)
    )
    if err > 1e-9 * max(1.0, max(float(np.abs(K).max()) for K in Kcal)):
        raise DesignError(f"{what}: gain recovery failed (error {err:.1e}); use --outputs full")
    return {
        "KP": np.stack(KP),
        "KI": np.stack([Kc[:, n:] for Kc in Kcal]),
        "KD": np.stack(KD),
        "X": Xv,
        "info": info,
        "lmi_max_eig": worst,
        "rho": rho_v,
        "plants": int(Acal.shape[0]),
        "meas": meas,
    }


def _tracking_cvxpy(
    Acal: np.ndarray, Bcal: np.ndarray, h: int, decay: float, kappa: float, eps: float,
    what: str,
) -> tuple[np.ndarray, list[np.ndarray], float, lmi.SolveInfo]:  # fmt: skip
    """The tracking LMI of :func:`design_tracking_box` through cvxpy (the fallback of
    :func:`ftc.synthesis.lmi_direct.state_feedback_box`; raises a one-line
    :class:`ftc.DesignError` when infeasible)."""
    nt, p = Bcal.shape[1], Bcal.shape[2]
    X = cp.Variable((nt, nt), symmetric=True)
    Y = [cp.Variable((p, nt)) for _ in range(h)]
    rho = cp.Variable(nonneg=True)
    cons = [X >> np.eye(nt), X << kappa * np.eye(nt)]
    for a, b in zip(Acal, Bcal, strict=True):
        for j in range(h):
            M = a @ X - b @ Y[j]
            cons.append(lmi.sym(M + M.T + 2 * decay * X) << -eps * np.eye(nt))
    for j in range(h):
        cons.append(lmi.bmat_sym([[rho * np.eye(p), Y[j]], [None, X]]) >> 0)
    info = lmi.solve(
        cp.Problem(cp.Minimize(rho + REG * cp.trace(X) / nt), cons),
        what,
        "lower the target decay rate or shrink the box",
    )
    Xs = lmi.solved(X)
    return (Xs + Xs.T) / 2, [lmi.solved(Yj) for Yj in Y], float(lmi.solved(rho)), info


@dataclass(frozen=True)
class RobustDesign:
    """Result of :func:`design_box`.

    Attributes
    ----------
    gains
        The certified gains (None when no candidate was certified at the target).
    certificate
        The robust certificate of ``gains`` (or of the last candidate tried).
    tried
        One row per candidate: ``{"tracking_decay", "certified_decay", "frozen_bound",
        "certified", "reason", "screened"}`` (``screened``: rejected by the feasibility
        check at the target rate, so ``certified_decay`` is None, "< target").
    scale
        Scale of the box the gains are certified on (1: the box asked for).
    scan
        Bisection on the scale when the box itself is not certified at the target, one
        row per step (``{"scale", "certified", "certified_decay", "frozen_bound"}``).
    binding
        Why the next larger scale fails (empty when the box itself is certified).
    """

    gains: Gains | None
    certificate: RobustCertificate | None
    tried: list[dict[str, Any]]
    scale: float
    scan: list[dict[str, Any]]
    binding: str
    wall_time: float

    @property
    def target_met(self) -> bool:
        return self.gains is not None and self.scale == 1.0


def _candidate(
    ts: TSModel,
    box: ParamBox,
    nominal: Params,
    polytope: str,
    tracking_decay: float,
    min_decay: float,
    kappa: float,
    l2: bool,
    design: dict[str, Any],
    screen: bool = False,
) -> tuple[Gains | None, RobustCertificate | None, dict[str, Any]]:
    """One design (tracking over the polytope, observer on the model) and its certificate
    (with ``screen``: the decay is bisected only when the target rate is feasible,
    :func:`ftc.synthesis.robust.certify_box`)."""
    row: dict[str, Any] = {
        "tracking_decay": tracking_decay,
        "observer_decay": design.get("decay_observer", DEFAULTS["decay_observer"]),
        "sigma": design.get("sigma", DEFAULTS["sigma"]),
        "certified": False,
        "certified_decay": None,
        "frozen_bound": None,
        "stage": "tracking",
    }
    pt = ratio_polytope(box, nominal, polytope)
    try:
        trk = design_tracking_box(ts, pt, default_h_int(ts.C), tracking_decay, design["kappa"])
        row["stage"] = "observer"
        base = design_gains(ts, params=nominal, **design)
    except DesignError as exc:
        row["reason"] = str(exc)
        return None, None, row
    row["stage"] = "certificate"
    gains = replace(base, KP=trk["KP"], KI=trk["KI"], KD=trk["KD"])
    prov = gains.provenance  # the tracking entries are the box LMI's, not section 3's
    prov["status"]["tracking"] = trk["info"].status
    prov["solve_time_s"]["tracking"] = trk["info"].to_json()
    prov["lmi_max_eig"]["tracking"] = trk["lmi_max_eig"]
    prov["design_decay"]["tracking"] = tracking_decay
    prov["max_abs_gain"].update(gain_sizes(KP=trk["KP"], KI=trk["KI"], KD=trk["KD"]))
    limit = design.get("max_gain", DEFAULTS["max_gain"])
    big = max(prov["max_abs_gain"], key=prov["max_abs_gain"].__getitem__)
    if prov["max_abs_gain"][big] > limit:
        row["reason"] = (
            f"the box design needs |{big}| up to {prov['max_abs_gain'][big]:.3g} > max_gain "
            f"{limit:g}"
        )
        row["stage"] = "tracking"
        return None, None, row
    cert = certify_box(
        ts, gains, box, nominal, polytope, kappa=kappa, min_decay=min_decay, l2=l2, screen=screen
    )
    row.update(
        certified=cert.certified,
        certified_decay=cert.decay_rate,
        frozen_bound=cert.frozen_bound,
        reason=cert.reason,
        screened=screen and cert.decay_rate is None,
    )
    return gains, cert, row


def _search(
    ts: TSModel,
    box: ParamBox,
    nominal: Params,
    polytope: str,
    min_decay: float,
    kappa: float,
    design: dict[str, Any],
) -> tuple[Gains | None, RobustCertificate | None, list[dict[str, Any]]]:
    """Retune along :data:`TRACKING_FACTORS` x :data:`OBSERVER_FACTORS` until the box
    certifies ``min_decay`` (see the module docstring)."""
    tried = []
    last: RobustCertificate | None = None
    obs0 = design.get("decay_observer", DEFAULTS["decay_observer"])
    sigma0 = design.get("sigma", DEFAULTS["sigma"])
    obs_ok = obs0
    schedule = list(zip(TRACKING_FACTORS, OBSERVER_FACTORS, SIGMA_FACTORS, strict=True))
    for n, (ft, fo, fs) in enumerate(schedule):
        obs = max(obs_ok, obs0 * fo)
        # all but the last candidate: one feasibility check at the target, no bisection
        screen = n < len(schedule) - 1

        def run(obs_decay: float, ft: float = ft, fs: float = fs, screen: bool = screen) -> Any:
            return _candidate(
                ts, box, nominal, polytope, ft * min_decay, min_decay, kappa, False,
                {**design, "decay_observer": obs_decay, "sigma": sigma0 * fs}, screen,
            )  # fmt: skip

        gains, cert, row = run(obs)
        if row["stage"] == "observer" and obs > obs_ok:  # keep the last feasible observer
            gains, cert, row = run(obs_ok)
        else:
            obs_ok = obs if row["stage"] != "observer" else obs_ok
        tried.append(row)
        last = cert or last
        if cert is not None and cert.certified:
            return gains, cert, tried
        if row["stage"] != "certificate":  # an LMI is infeasible: asking more cannot help
            break
    return None, last, tried


def design_box(
    ts_model: TSModel,
    box: ParamBox,
    nominal: Params,
    min_decay: float = TARGET_DECAY,
    polytope: str = "hull",
    cert_kappa: float = KAPPA,
    scale_steps: int = SCALE_STEPS,
    l2: bool = True,
    name: str = "robust-design",
    **design: Any,
) -> RobustDesign:
    """Gains certified over ``box`` with error-loop decay rate ``>= min_decay``.

    Parameters
    ----------
    ts_model
        Design model (C = I4 or [I3 0]); the observer is designed on it.
    box, nominal
        Relative box of physical parameters around the plant ``nominal``.
    min_decay
        Decay rate [1/s] the whole error loop must reach on every plant of the box.
    polytope
        Ratio polytope of the certificate and of the tracking LMI (``"hull"``, default, or
        ``"box"``), :func:`ftc.synthesis.robust.ratio_polytope`.
    cert_kappa
        Condition-number bound of the certificate's Lyapunov matrix (the design LMIs'
        own ``kappa`` is one of ``design``).
    scale_steps
        Bisection steps on the box scale when the box itself is not certified.
    l2
        Add the L2-gain bounds to the final certificate (the verdict is the decay one;
        not the equivalent fault's remainder: ``ftc certify --box`` on the gains adds it).
    design
        Further keyword arguments of :func:`ftc.synthesis.design.design_gains` (observer
        settings; the tracking settings are replaced by the box LMI).

    Returns
    -------
    RobustDesign
        With the certified gains (their provenance records the box, the scale, the
        certificate and the retuning rows), or, when no scale is certified, ``gains=None``.
    """
    t0 = time.perf_counter()
    if not (np.isfinite(min_decay) and min_decay > 0):
        raise FTCError(f"min_decay={min_decay!r} must be a positive decay rate [1/s]")
    for key in ("decay_tracking", "partial", "KD", "H_int"):
        if key in design:
            raise FTCError(f"{key} is set by the box design; do not pass it")
    design.setdefault("kappa", DEFAULTS["kappa"])
    gains, cert, tried = _search(ts_model, box, nominal, polytope, min_decay, cert_kappa, design)
    scale, scan, binding = 1.0, [], ""
    if gains is None:
        binding = _why(tried, min_decay)
        lo, hi = 0.0, 1.0
        best: tuple[Gains, RobustCertificate] | None = None
        for _ in range(scale_steps):
            mid = 0.5 * (lo + hi)
            g, c, rows = _search(
                ts_model, box.scaled(mid), nominal, polytope, min_decay, cert_kappa, design
            )
            scan.append(
                {
                    "scale": mid,
                    "certified": g is not None,
                    "certified_decay": rows[-1]["certified_decay"],
                    "frozen_bound": rows[-1]["frozen_bound"],
                    "reason": rows[-1]["reason"],
                }
            )
            if g is not None and c is not None:
                lo, best = mid, (g, c)
            else:
                hi, binding = mid, _why(rows, min_decay)
        if best is None:
            return RobustDesign(None, cert, tried, 0.0, scan, binding, time.perf_counter() - t0)
        gains, cert = best
        scale = lo
        box = box.scaled(lo)
    assert gains is not None and cert is not None
    # the search's certificate of these gains on this box, with the L2 bounds added (the
    # verdict is the decay one, as before; the decay is not certified again)
    if not cert.certified:  # pragma: no cover - the search keeps certified candidates only
        raise DesignError(f"box design: the final certificate fails: {cert.reason}")
    if l2:
        cert = add_l2(cert, remainder=False)
    gains = replace(gains, name=name)
    gains.settings.update(
        {
            "method": "lmi-box",
            "box": box.to_json(),
            "box_scale": scale,
            "polytope": polytope,
            "min_decay": min_decay,
            "decay_tracking": None,
            "partial": "derivative" if gains.C.shape[0] < gains.C.shape[1] else None,
        }
    )
    gains.provenance.update(
        {
            "method": "lmi-box",
            "robust_certificate": cert.summary(),
            "box_design": {"tried": tried, "scan": scan, "scale": scale, "binding": binding},
        }
    )
    return RobustDesign(gains, cert, tried, scale, scan, binding, time.perf_counter() - t0)


def _why(rows: list[dict[str, Any]], target: float) -> str:
    """The binding constraint of the last failed candidate, in words."""
    last = rows[-1]
    at = (
        f"tracking decay {last['tracking_decay']:.3g}, observer decay "
        f"{last['observer_decay']:.3g}, sigma {last['sigma']:g}"
    )
    if last["stage"] != "certificate":
        return f"the {last['stage']} LMI ({at}): {last['reason']}"
    fb, cd = last["frozen_bound"], last["certified_decay"]
    if fb < target:
        return (
            f"the plants: a frozen loop in the box decays at {fb:.4f} 1/s < {target:g} 1/s, "
            f"which no certificate can beat ({at})"
        )
    return (
        "the common quadratic Lyapunov function of the coupled loop: certified "
        + (
            f"< {target:g} 1/s"
            if last.get("screened")
            else "none" if cd is None else f"{cd:.4f} 1/s"
        )
        + f" with every frozen loop at {fb:.4f} 1/s or faster ({at})"
    )


def design_table(res: RobustDesign, target: float) -> str:
    """Human-readable report of :func:`design_box`: the retuning rows, the scale scan, the
    verdict and the final robust certificate."""

    def rate(x: float | None) -> str:
        return "-" if x is None else f"{x:.4f}"

    lines = [
        f"robust design (target decay {target:g} 1/s), retuning:",
        f"{'tracking':>9} {'observer':>9} {'sigma':>6} {'certified':>10} {'frozen':>8}  verdict",
    ]
    for row in res.tried:
        lines.append(
            f"{row['tracking_decay']:9.3g} {row['observer_decay']:9.3g} {row['sigma']:6.3g} "
            f"{f'< {target:g}' if row.get('screened') else rate(row['certified_decay']):>10} "
            f"{rate(row['frozen_bound']):>8}  "
            + ("certified" if row["certified"] else row["reason"])
        )
    if res.scan:
        lines.append("box scale bisection (factors lo^s, hi^s):")
        for row in res.scan:
            lines.append(
                f"  s = {row['scale']:.4f}: "
                + ("certified" if row["certified"] else "not certified")
                + f", certified decay {rate(row['certified_decay'])}, frozen bound "
                f"{rate(row['frozen_bound'])}"
            )
    if res.certificate is not None and res.gains is not None:
        lines += ["", res.certificate.table()]
    if res.target_met:
        lines.append(f"robust design: the whole box is certified at {target:g} 1/s")
    elif res.gains is not None and res.certificate is not None:
        lines.append(
            f"robust design: the box is not certified at {target:g} 1/s; largest certified "
            f"scale s = {res.scale:.4f} ({res.certificate.polytope.box.label()}); binding: "
            f"{res.binding}"
        )
    else:
        lines.append(f"robust design: no box scale certified; binding: {res.binding}")
    return "\n".join(lines)
