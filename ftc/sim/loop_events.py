"""The events the limit-aware law records during a run, as texts (both engine loops).

A fault that exceeds the actuator's authority and a stuck actuator detected
(:mod:`ftc.control.antiwindup`) become ``(t, level, text)`` events of the run
(:attr:`ftc.sim.loop_io.BatchOutput.events`).
"""

from __future__ import annotations

import numpy as np

#: At most this many "fault exceeds actuator authority" events per run (then one note).
MAX_AUTHORITY_EVENTS = 10
#: An excess of authority closer than this [s] to the previous one continues it.
AUTHORITY_GAP = 0.5


def authority_text(need: float, limit: float) -> str:
    """The event text of a fault exceeding the actuator's authority."""
    return (f"fault exceeds actuator authority: |u + compensation| = {need:.5g} V, beyond "
            f"the {limit:g} V limit")  # fmt: skip


def stuck_text(value: float, t: float) -> str:
    """The event text of a stuck actuator detected at ``t`` with the value estimated."""
    return (f"actuator stuck at {value:.3g} V from {t:.3f} s (detected; integral and "
            "adaptation frozen, command held)")  # fmt: skip


def note_unlisted(events: list[list[tuple[float, str, str]]], n_exceed: np.ndarray) -> None:
    """Append, per run, one note on the excesses of authority beyond
    :data:`MAX_AUTHORITY_EVENTS` not listed."""
    for b in np.flatnonzero(n_exceed > MAX_AUTHORITY_EVENTS):
        events[b].append((events[b][-1][0], "INFO", f"{n_exceed[b] - MAX_AUTHORITY_EVENTS} "
                          "further excesses of actuator authority not listed"))
