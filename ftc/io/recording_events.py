"""Events and phase lanes of a run: sector crossings, actuator saturation, fault windows.

Events are ``(t, level, text)`` triples for the recording's text log (``/events``);
:func:`phase_lanes` gives the state lanes ``/phases/<lane>`` of the viewer's errors tab
(see ``docs/recording.md``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

import numpy as np

from ftc.io.recording_layout import VERMILLION, YELLOW


def _times(traj: Mapping[str, np.ndarray], n: int) -> np.ndarray:
    return np.asarray(traj["t"], dtype=float) if "t" in traj else np.arange(n, dtype=float)


def sector_events(traj: Mapping[str, np.ndarray]) -> list[tuple[float, str, str]]:
    """Events where ``in_sector`` changes (NaN rows, e.g. after divergence, are skipped)."""
    ins = traj.get("in_sector")
    if ins is None:
        return []
    ins = np.asarray(ins, dtype=float)
    t = _times(traj, ins.size)
    ok = np.isfinite(ins[1:]) & np.isfinite(ins[:-1])
    ks = np.flatnonzero(ok & (ins[1:] != ins[:-1])) + 1
    out = []
    for k in ks:
        left = ins[k] == 0
        text = "left the sector |theta_l| <= pi/2" if left else "back in the sector"
        out.append((float(t[k]), "WARN" if left else "INFO", text))
    if ins.size and ins[0] == 0:
        out.insert(0, (float(t[0]), "WARN", "starts outside the sector |theta_l| <= pi/2"))
    return out


def saturated(traj: Mapping[str, np.ndarray], limit: float) -> np.ndarray | None:
    """Rows where the actuator input sits at its voltage limit, ``|u_act| >= limit``
    (the actuator clips ``u_act`` to exactly the limit); None without limit or ``u_act``."""
    u = traj.get("u_act")
    if u is None or not math.isfinite(limit):
        return None
    with np.errstate(invalid="ignore"):
        return np.abs(np.asarray(u, dtype=float)) >= limit


def saturation_events(traj: Mapping[str, np.ndarray], limit: float) -> list[tuple[float, str, str]]:
    """Events where ``u_act`` reaches or leaves its voltage limit ``limit`` [V]."""
    sat = saturated(traj, limit)
    if sat is None:
        return []
    t = _times(traj, sat.size)
    edges = np.flatnonzero(sat[1:] != sat[:-1]) + 1
    if sat.size and sat[0]:
        edges = np.r_[0, edges]
    return [
        (float(t[k]), "WARN", f"actuator saturated: |u_act| = {limit:g} V")
        if sat[k]
        else (float(t[k]), "INFO", "actuator out of saturation")
        for k in edges
    ]


def phase_lanes(
    traj: Mapping[str, np.ndarray],
    fault_windows: Sequence[tuple[float, float, str]] = (),
    voltage_limit: float = math.inf,
) -> dict[str, list[tuple[float, str]]]:
    """State lanes ``/phases/<lane>``: ``(t, state)`` at the run's start and every change.

    ``fault`` from ``fault_windows`` (``(start, end, label)``: the labels of the windows
    active, ``none`` between them), ``sector`` from ``in_sector``, ``saturation`` from
    ``u_act`` and ``voltage_limit``, ``run`` (``diverged`` from the first row whose link
    angle is not finite) when the run diverged.
    """
    t = _times(traj, len(next(iter(traj.values()))))
    t0, lanes = float(t[0]), {}
    if fault_windows:
        edges = {float(x) for a, b, _ in fault_windows for x in (a, b)}
        cuts = sorted({t0} | {x for x in edges if t0 <= x <= float(t[-1])})
        lane, last = [], None
        for c in cuts:
            on = [lbl for a, b, lbl in fault_windows if a <= c < b]
            state = " + ".join(dict.fromkeys(on)) or "none"
            if state != last:
                lane.append((c, state))
                last = state
        lanes["fault"] = lane

    def from_mask(mask: np.ndarray, tt: np.ndarray, yes: str, no: str) -> list[tuple[float, str]]:
        ks = np.r_[0, np.flatnonzero(mask[1:] != mask[:-1]) + 1]
        return [(float(tt[k]), yes if mask[k] else no) for k in ks]

    ins = traj.get("in_sector")
    if ins is not None:
        ins = np.asarray(ins, dtype=float)
        ok = np.isfinite(ins)  # NaN rows (after divergence) are neither in nor out
        if ok.any():
            lanes["sector"] = from_mask(ins[ok] != 0, t[ok], "inside", "outside")
    sat = saturated(traj, voltage_limit)
    if sat is not None:
        lanes["saturation"] = from_mask(sat, t, "saturated", "free")
    angle = traj.get("theta_l")
    if angle is not None and not np.isfinite(np.asarray(angle, dtype=float)).all():
        bad = ~np.isfinite(np.asarray(angle, dtype=float))
        lanes["run"] = from_mask(np.maximum.accumulate(bad), t, "diverged", "running")
    return lanes


#: State colours of the phase lanes (any other state: grey).
PHASE_COLOURS = {
    "none": (80, 80, 80), "inside": (0, 110, 80), "outside": VERMILLION,
    "free": (80, 80, 80), "saturated": YELLOW, "running": (0, 110, 80), "diverged": VERMILLION,
}  # fmt: skip
