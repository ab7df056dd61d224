"""The envelope against the nominal certificate: the points it covers must not diverge.

The nominal certificate (:func:`ftc.synthesis.certificate.certify`: a common Lyapunov
matrix of the closed-loop error system over every vertex) covers the loop on its design
model: a point of the search is *covered* when its plant is the design model (the plant
parameters equal ``design_params``), every fault component is additive
(:data:`ftc.sim.actuator.ADDITIVE`: with ``K_f = I`` and the corrected observer the fault
itself cancels and only its rate enters, docs/design.md), there is no voltage limit and the
derivative is the model-based one. The certificate says the error loop decays there for any
bounded input; it says nothing of a criterion's threshold, so a covered point may fail a
criterion (a large fault's tracking transient), but a covered point that *diverged* is a
contradiction between the simulation and the certificate: the report says so and
``ftc envelope`` exits 1. Plant-factor, loss and voltage-limit envelopes leave the covered
set (except a plant factor of exactly 1); the box and saturation certificates
(:mod:`ftc.synthesis.robust`, :mod:`ftc.synthesis.saturation`) are not consulted yet.
"""

from __future__ import annotations

import math
from typing import Any

from ftc.config.scenario import Scenario
from ftc.control.gains import Gains
from ftc.sim.actuator import ADDITIVE
from ftc.suite.batch import design_model

__all__ = ["check_certificate", "covered"]


def covered(s: Scenario) -> bool:
    """Whether the nominal certificate covers the point ``s`` (see the module)."""
    return (
        s.params == s.design_params
        and all(f.type in ADDITIVE for f in s.faults)
        and math.isinf(s.voltage_limit)
        and s.controller.enabled
        and s.controller.observer == "corrected"
        and s.controller.derivative == "model"
    )


def check_certificate(
    base: Scenario, gains: Gains, points: list[tuple[Scenario, dict[str, Any]]]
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
    cert = certify(design_model(base, gains), gains, "corrected", "model")
    inside = [row for s, row in points if covered(s)]
    bad = [row for row in inside if row.get("diverged")]
    return {
        "certified": bool(cert.certified),
        "decay_rate": cert.decay_rate,
        "reason": cert.reason,
        "covered": len(inside),
        "diverged_covered": len(bad),
        "consistent": not (cert.certified and bad),
    }
