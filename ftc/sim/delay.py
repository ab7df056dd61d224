"""Constant transport delays over physics steps: a ring buffer per delayed signal.

The engine delays the measurement the controller reads (``[controller]
measurement_delay``) and the command the actuator receives (``input_delay``) by a whole
number of physics steps ``d`` (a delay in control periods times the period's steps, always
an integer: ``docs/timing.md``). Not in the paper, whose loop has no delay.

One :meth:`DelayLine.push` per physics step costs one copy of a (B, ...) row, whatever
``d``: no shifting of arrays.
"""

from __future__ import annotations

import numpy as np

__all__ = ["DelayLine"]


class DelayLine:
    """A signal delayed by ``steps`` pushes: ``push(v_k)`` returns ``v_{k - steps}``.

    Before ``steps`` values have been pushed it returns ``initial`` (what the receiving end
    holds before the first delayed value arrives).

    Parameters
    ----------
    steps
        The delay in pushes (physics steps), >= 1.
    initial
        (B, ...) the value returned for the first ``steps`` pushes.
    """

    def __init__(self, steps: int, initial: np.ndarray) -> None:
        if steps < 1:
            raise ValueError(f"a delay line needs at least one step of delay, not {steps}")
        self.buf = np.repeat(np.asarray(initial, dtype=float)[None], steps, axis=0)
        self.i = 0

    def push(self, value: np.ndarray) -> np.ndarray:
        """Store this step's ``value`` (B, ...) and return the one ``steps`` pushes old."""
        out = self.buf[self.i].copy()
        self.buf[self.i] = value
        self.i = (self.i + 1) % self.buf.shape[0]
        return out
