"""The envelope against the nominal certificate: the points it covers must not diverge.

The nominal certificate (:func:`ftc.synthesis.certificate.certify`: a common Lyapunov
matrix of the closed-loop error system over every vertex) covers the loop on its design
model: a point of the search is *covered* when its plant is the design model (the plant
parameters equal ``design_params``), every fault component is additive
(:data:`ftc.sim.actuator.ADDITIVE`: with ``K_f = I`` and the corrected observer the fault
itself cancels and only its rate enters, docs/design.md), there is no voltage limit, the
derivative is the model-based one, the controller runs at every physics step without delay
and no sensor is faulty. The certificate says the error loop decays there for any
bounded input; it says nothing of a criterion's threshold, so a covered point may fail a
criterion (a large fault's tracking transient), but a covered point that *diverged* is a
contradiction between the simulation and the certificate: the report says so and
``ftc envelope`` exits 1. Plant-factor, loss and voltage-limit envelopes leave the covered
set (except a plant factor of exactly 1).

With a box (``--box``, :mod:`ftc.config.box`) the robust certificate over that box of
plants (:func:`ftc.synthesis.robust.certify_box`, hull polytope) is checked the same way:
a point is covered when every plant factor (against the design parameters) lies in the
box, with the same conditions on faults, limit and controller. Neither covers a control
period, a delay (the sampled-data loop, docs/sampled.md) or a sensor fault. Points under a
voltage limit are checked against the saturation certificate by
:mod:`ftc.envelope.saturation`.
"""

from __future__ import annotations

import math
from typing import Any

from ftc.config.box import ParamBox
from ftc.config.scenario import Scenario
from ftc.control.gains import Gains
from ftc.sim.actuator import ADDITIVE
from ftc.suite.batch import design_model

__all__ = ["check_certificate", "covered"]


def covered(s: Scenario, box: ParamBox | None = None) -> bool:
    """Whether the nominal certificate (``box`` None) or the box certificate covers the
    point ``s`` (see the module)."""
    if box is None:
        plant_ok = s.params == s.design_params
    else:  # the factor a point was given, up to the rounding of p = d x factor
        d, p = s.design_params.to_dict(), s.params.to_dict()
        tol = 1e-12
        plant_ok = True
        for n, dn in d.items():
            lo, hi = box.factors.get(n, (1.0, 1.0))
            r = p[n] / dn if dn != 0 else (1.0 if p[n] == 0 else math.inf)
            plant_ok = plant_ok and lo * (1 - tol) <= r <= hi * (1 + tol)
    return (
        plant_ok
        and all(f.type in ADDITIVE for f in s.faults)
        and math.isinf(s.voltage_limit)
        and s.controller.enabled
        and s.controller.observer == "corrected"
        and s.controller.derivative == "model"
        and s.timing_steps == (1, 0, 0)  # the continuous loop (docs/sampled.md: a period)
        and not s.sensor_faults
    )


def check_certificate(
    base: Scenario,
    gains: Gains,
    points: list[tuple[Scenario, dict[str, Any]]],
    box: ParamBox | None = None,
) -> dict[str, Any]:
    """The nominal certificate of ``gains`` and how the evaluated points agree with it.

    Parameters
    ----------
    base
        The scenario as given (its design model, observer and derivative).
    gains
        The gains searched.
    points
        Every evaluated point: its scenario and its stored row (``diverged``).
    box
        Also check the robust certificate over this box (the result's ``box`` entry, the
        same keys and the box's ``label``).

    Returns
    -------
    dict
        ``certified``, ``decay_rate`` [1/s], ``reason``; ``covered`` (points the
        certificate covers), ``diverged_covered`` (those that diverged) and ``consistent``
        (False only when a covered point diverged under a certified design).
    """
    from ftc.synthesis.certificate import certify

    if base.controller.derivative != "model" or base.controller.observer != "corrected":
        return {"certified": None, "reason": "only the model-based derivative and the "
                "corrected observer are certified", "consistent": True}  # fmt: skip
    model = design_model(base, gains)
    cert = certify(model, gains, "corrected", "model")
    out = _agreement(cert.certified, cert.decay_rate, cert.reason, points, None)
    if box is not None:
        from ftc.synthesis.robust import certify_box

        rc = certify_box(model, gains, box, base.design_params, polytope="hull", l2=False)
        why = "certified" if rc.certified else "not certified"
        out["box"] = {
            "label": box.label(),
            **_agreement(rc.certified, rc.decay_rate, why, points, box),
        }
        out["consistent"] = out["consistent"] and out["box"]["consistent"]
    return out


def _agreement(
    certified: bool,
    rate: float | None,
    reason: str,
    points: list[tuple[Scenario, dict[str, Any]]],
    box: ParamBox | None,
) -> dict[str, Any]:
    inside = [row for s, row in points if covered(s, box)]
    bad = [row for row in inside if row.get("diverged")]
    return {
        "certified": bool(certified),
        "decay_rate": rate,
        "reason": reason,
        "covered": len(inside),
        "diverged_covered": len(bad),
        "consistent": not (certified and bad),
    }
