"""The gains a scenario asks for, resolved before any simulation and handed to the engine.

``controller.gains`` names one of: ``"paper"``, the printed gains of section 4.2, which run
with the printed model they were designed on (:func:`ftc.model.ts.printed_ts_model`);
``"design"``, the certified LMI design (:func:`ftc.synthesis.design.design_gains`) for the
scenario's design parameters and outputs; ``"design_period"``, the design for the
scenario's control period (:func:`ftc.synthesis.discrete_design.design_for_period`,
docs/sampled.md: a discrete tracking LMI at the period, what ``ftc design --period TS``
writes); or a gains file (``docs/gains.md``). A :class:`GainsResolver` designs each
distinct request (design parameters, outputs, and for ``"design_period"`` the period and
the physics step) once; its cache lives as long as the resolver (one command), not the
process.
"""

from __future__ import annotations

import numpy as np

from ftc import DesignError, FTCError
from ftc.config.scenario import Scenario
from ftc.control.gains import Gains, load_gains, paper_gains
from ftc.model.params import Params
from ftc.model.ts import build_ts_model, output_matrix
from ftc.sim.runsize import notify
from ftc.suite.batch import design_model, period_warning
from ftc.synthesis.design import design_gains
from ftc.synthesis.discrete_design import design_for_period

__all__ = ["GainsResolver", "resolve_gains"]


class GainsResolver:
    """Resolves scenarios' gains, designing each (design parameters, outputs) pair once."""

    def __init__(self) -> None:
        self._designs: dict[tuple[Params, str, float, float], Gains] = {}
        self._warned: set[str] = set()  # each gains-period warning once

    def __call__(self, s: Scenario) -> Gains:
        """The gains scenario ``s`` asks for, checked against its outputs and T-S model."""
        spec = s.controller.gains
        if spec == "paper":
            g = paper_gains()
        elif spec in ("design", "design_period"):
            # the continuous design has no period (0.0 in the key)
            period = 0.0 if spec == "design" else s.timing_steps[0] * s.dt
            key = (s.design_params, s.outputs, period, s.dt if period else 0.0)
            if key not in self._designs:
                model = build_ts_model(s.design_params, s.outputs)
                if spec == "design":
                    self._designs[key] = design_gains(model, params=s.design_params)
                else:
                    g, cert = design_for_period(model, period, s.dt, params=s.design_params)
                    if not cert.certified:
                        raise DesignError(
                            f"{s.source}: controller.gains = 'design_period': no design "
                            f"certified at the period {period:g} s ({cert.reason})"
                        )
                    self._designs[key] = g
            g = self._designs[key]
        else:
            try:
                g = load_gains(spec)
            except FTCError as exc:  # the message names the gains file; say which scenario
                raise FTCError(f"{s.source}: controller.gains: {exc}") from None
        _check_fit(s, g)
        warning = period_warning(s, g)
        if warning is not None and warning not in self._warned:
            self._warned.add(warning)
            notify([warning])
        return g

    def all(self, scenarios: list[Scenario]) -> list[Gains]:
        """The gains of every scenario, in order (designs shared between scenarios)."""
        return [self(s) for s in scenarios]


def resolve_gains(scenarios: list[Scenario]) -> list[Gains]:
    """The gains of every scenario, resolved by one :class:`GainsResolver`."""
    return GainsResolver().all(scenarios)


def _check_fit(s: Scenario, g: Gains) -> None:
    """Gains made for the scenario's output matrix and its T-S model's dimensions."""
    spec = s.controller.gains
    C = output_matrix(s.outputs)
    if g.C.shape != C.shape or not np.array_equal(g.C, C):
        raise FTCError(
            f"{s.source}: controller.gains {spec!r} were made for C of shape {g.C.shape} "
            f"but the scenario has outputs={s.outputs!r} (C of shape {C.shape})"
        )
    ts = design_model(s, g)
    have = (g.N.shape[0], g.N.shape[1], g.G.shape[2])
    want = (ts.A.shape[0], ts.A.shape[1], ts.B.shape[2])
    if have != want:
        raise FTCError(
            f"{s.source}: controller.gains {spec!r} have {have[0]} vertices, {have[1]} states "
            f"and {have[2]} input(s); the T-S model has {want[0]}, {want[1]} and {want[2]}"
        )
