"""The controller's timing on the physics grid: the control period and the delays in
whole physics steps (``docs/timing.md``).

MuJoCo steps at ``dt``; the controller runs every ``N`` steps (``Ts = N dt``) and its
delays are given in control periods, exact only when ``delay x N`` is a whole number of
steps. The rule "a whole number of physics steps" is :func:`whole_steps` (one tolerance,
:data:`GRID_TOL`), used by the scenario reader (:mod:`ftc.config.scenario`) and the
sampled-data certificate's :class:`ftc.synthesis.sampled.Timing`, each with its own error
text; the conversion from seconds and periods to steps is :meth:`Timing.from_seconds`,
the engine's timing (:attr:`ftc.sim.loop_io.BatchInputs.timing`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

#: Relative tolerance of "a whole number of physics steps" (absolute below one step):
#: float round-off of ``period / dt`` and ``delay x N`` (``0.35 / 0.05`` is
#: ``6.999999999999999``) is far below it, a genuine fraction of a step far above it.
GRID_TOL = 1e-9


def whole_steps(steps: float) -> int | None:
    """``steps`` (a number of physics steps) as an integer, or None when it is not whole.

    Whole means within ``GRID_TOL x max(1, steps)`` of an integer; a value that is not
    finite is not whole.
    """
    if not math.isfinite(steps):
        return None
    n = round(steps)
    if abs(steps - n) > GRID_TOL * max(1.0, abs(steps)):
        return None
    return int(n)


@dataclass(frozen=True)
class Timing:
    """When the controller runs and how late its signals are, in physics steps ``dt``.

    The controller runs at the control instants ``t_k = k N dt`` and holds its command in
    between (zero-order hold); it reads the measurement taken ``measurement_steps``
    earlier, and the actuator receives each command ``input_steps`` later (0 V before the
    first one arrives). ``discretisation`` is how the software states advance over a
    period: ``"rk4"`` (one RK4 step of size ``N dt``) or ``"exact"`` (the matrix
    exponential of the affine dynamics with the inputs held). See ``docs/timing.md``.
    """

    period_steps: int = 1
    measurement_steps: int = 0
    input_steps: int = 0
    discretisation: str = "rk4"

    @classmethod
    def from_seconds(
        cls,
        period: float | None,
        dt: float,
        measurement_delay: float = 0.0,
        input_delay: float = 0.0,
        discretisation: str = "rk4",
    ) -> Timing:
        """The timing of a control period ``period`` [s] (None: every physics step ``dt``)
        and delays in control periods: ``N = period / dt``, ``d_y = measurement_delay x N``,
        ``d_u = input_delay x N``, each rounded to the nearest step (the readers refuse
        values that are not whole with :func:`whole_steps` first)."""
        n = 1 if period is None else int(round(period / dt))
        return cls(
            period_steps=n,
            measurement_steps=int(round(measurement_delay * n)),
            input_steps=int(round(input_delay * n)),
            discretisation=discretisation,
        )
