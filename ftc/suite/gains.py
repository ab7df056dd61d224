"""The gains a scenario asks for, resolved before any simulation and handed to the engine.

``controller.gains`` names one of: ``"paper"``, the printed gains of section 4.2, which run
with the printed model they were designed on (:func:`ftc.model.ts.printed_ts_model`);
``"design"``, the certified LMI design (:func:`ftc.synthesis.design.design_gains`) for the
scenario's design parameters and outputs; or a gains file (``docs/gains.md``). A
:class:`GainsResolver` designs each distinct (design parameters, outputs) pair once; its
cache lives as long as the resolver (one command), not the process.
"""

from __future__ import annotations

import numpy as np

from ftc import FTCError
from ftc.config.scenario import Scenario
from ftc.control.gains import Gains, load_gains, paper_gains
from ftc.model.params import Params
from ftc.model.ts import build_ts_model, output_matrix
from ftc.sim.runsize import notify
from ftc.suite.batch import design_model, period_warning
from ftc.synthesis.design import design_gains

__all__ = ["GainsResolver", "resolve_gains"]


class GainsResolver:
    """Resolves scenarios' gains, designing each (design parameters, outputs) pair once."""

    def __init__(self) -> None:
        self._designs: dict[tuple[Params, str], Gains] = {}
        self._warned: set[str] = set()  # each gains-period warning once

    def __call__(self, s: Scenario) -> Gains:
        """The gains scenario ``s`` asks for, checked against its outputs and T-S model."""
        spec = s.controller.gains
        if spec == "paper":
            g = paper_gains()
        elif spec == "design":
            key = (s.design_params, s.outputs)
            if key not in self._designs:
                model = build_ts_model(s.design_params, s.outputs)
                self._designs[key] = design_gains(model, params=s.design_params)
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
