"""The scenario keys of sensor faults, fault triggers and detection (docs/scenarios.md).

``[[sensor_fault]]`` tables (:class:`ftc.sim.sensor.SensorFaultSpec`), the ``when`` /
``until`` / ``repeat`` keys of any fault (:mod:`ftc.sim.condition`) and the ``[detection]``
table (:class:`ftc.sim.detection.DetectionSpec`). Every error is one line naming the key.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

from ftc import FTCError
from ftc.config.checks import choice, number, table
from ftc.sim.condition import TRIGGER_KEYS, parse_trigger
from ftc.sim.detection import CALIBRATE_MIN, DETECTION_METRICS, DetectionSpec
from ftc.sim.sensor import DROPOUT_MODES, SENSOR_KEYS, SENSOR_KINDS, SensorFaultSpec

#: A sensor fault of these kinds needs one of these keys to act.
SENSOR_NEEDS: dict[str, tuple[str, ...]] = {
    "bias": ("value",),
    "drift": ("slope", "offset"),
    "scale": ("gain",),
    "noise": ("std",),
}


def tables(data: dict[str, Any], key: str) -> list[dict[str, Any]]:
    """The array of tables ``[[key]]`` (a single table is one)."""
    raw = data.get(key, [])
    if isinstance(raw, dict):
        raw = [raw]
    if not isinstance(raw, list) or not all(isinstance(f, dict) for f in raw):
        raise FTCError(f"{key} must be a table or an array of tables ([[{key}]])")
    return raw


def window(raw: dict[str, Any], where: str) -> tuple[float, float]:
    """A fault's ``start`` and ``end`` (end may be inf), ``0 <= start < end``."""
    for key in ("start", "end"):
        if key in raw and not (key == "end" and raw[key] == math.inf):
            number(f"{where}.{key}", raw[key])
    start, end = float(raw.get("start", 0.0)), float(raw.get("end", math.inf))
    if start < 0 or not end > start:
        raise FTCError(f"{where}: window start={start} end={end} must satisfy 0 <= start < end")
    return start, end


def parse_sensor_fault(raw: dict[str, Any], where: str, channels: list[str]) -> SensorFaultSpec:
    """One ``[[sensor_fault]]`` table; ``channels`` are the measured outputs."""
    kind = raw.get("type")
    if kind not in SENSOR_KINDS:
        raise FTCError(f"{where}.type={kind!r}: expected one of {', '.join(SENSOR_KINDS)}")
    allowed = {"type", "channel", "start", "end", *SENSOR_KEYS[kind], *TRIGGER_KEYS}
    for key in raw:
        if key not in allowed:
            raise FTCError(f"{where}: unknown key {key!r} for a {kind} sensor fault")
    if "channel" not in raw:
        raise FTCError(f"{where}.channel missing: one of {', '.join(channels)}")
    if raw["channel"] not in channels:
        raise FTCError(
            f"{where}.channel={raw['channel']!r} is not a measured output "
            f"(measured: {', '.join(channels)})"
        )
    start, end = window(raw, where)
    vals: dict[str, float] = {}
    for key in SENSOR_KEYS[kind]:
        if key in raw and key != "mode":
            v = number(f"{where}.{key}", raw[key], integer=key == "seed",
                       nonnegative=key in ("std", "seed"))  # fmt: skip
            vals[key] = float(v) if key != "seed" else int(v)
    needs = SENSOR_NEEDS.get(kind, ())
    if needs and not any(k in vals for k in needs):
        keys = " or ".join(repr(k) for k in needs)
        raise FTCError(f"{where}: a {kind} sensor fault without {keys} never acts")
    mode = choice(f"{where}.mode", raw.get("mode", "hold"), DROPOUT_MODES)
    return SensorFaultSpec(kind, raw["channel"], start, end, vals, mode,
                           parse_trigger(raw, where))  # fmt: skip


def parse_detection(
    raw: Any, m: int, duration: float, dt: float,
    faults: list[tuple[str, float, float]] | None = None, own_loop: bool = False,
    scored: bool = False,
) -> DetectionSpec | None:  # fmt: skip
    """The ``[detection]`` table (None when absent and not ``scored``); ``m`` outputs.

    ``faults`` are the windows ``(key, start, end)`` of every fault (a triggered fault's
    window: the earliest it can act); ``own_loop``: the controller runs at a period or
    with a delay, where the default scales are calibrated on the run (docs/sensing.md).
    """
    if raw is None:
        if not (scored and own_loop):
            return None
        raw = {}
    d = table("detection", raw, set(DetectionSpec.__dataclass_fields__))
    kw: dict[str, Any] = {}
    for key in ("threshold", "persist", "fhat_scale"):
        if key in d:
            kw[key] = float(number(f"detection.{key}", d[key], positive=True))
    for key in ("start", "isolate_after"):
        if key in d:
            kw[key] = float(number(f"detection.{key}", d[key], nonnegative=True))
    if kw.get("start", 0.0) >= duration:
        raise FTCError(f"detection.start={kw['start']} lies outside the run (duration={duration})")
    if kw.get("persist", dt) < dt:
        raise FTCError(f"detection.persist={kw['persist']} is shorter than one step (dt={dt})")
    if "scale" in d:
        s = d["scale"]
        if not isinstance(s, list) or len(s) != m:
            raise FTCError(f"detection.scale must be a list of {m} numbers (one per output)")
        kw["scale"] = tuple(float(number(f"detection.scale[{i}]", v, positive=True))
                            for i, v in enumerate(s))  # fmt: skip
    spec = DetectionSpec(**kw)
    return replace(spec, calibrate=calibration(d.get("calibrate"), spec, faults or [],
                                               own_loop, duration))  # fmt: skip


def calibration(
    raw: Any, d: DetectionSpec, faults: list[tuple[str, float, float]], own_loop: bool,
    duration: float,
) -> tuple[float, float] | None:  # fmt: skip
    """``detection.calibrate``: the window ``[t0, t1)`` on which the scales are the
    residuals' RMS, or None (the fixed scales). ``false``: None; absent: at a period or
    with a delay (``own_loop``), unless both ``scale`` and ``fhat_scale`` are given, the
    first half of the fault-free stretch ``[start, first fault)`` (the run without a fault:
    ``[start, duration)``). Refused: a window shorter than
    :data:`ftc.sim.detection.CALIBRATE_MIN`, outside the run, or overlapping a fault."""
    if raw is False:
        return None
    if raw is None or raw is True:
        if not (own_loop or raw is True) or (d.scale is not None and d.fhat_scale is not None):
            return None
        end = min((a for _, a, _ in faults), default=duration)
        t0, t1 = d.start, d.start + (end - d.start) / 2
        if t1 - t0 < CALIBRATE_MIN:
            raise FTCError(
                f"detection: the residual scales of a loop at a period or with a delay are "
                f"calibrated on the first half of the fault-free stretch [{d.start:g}, "
                f"{end:g}) s, here {max(t1 - t0, 0.0):g} s, shorter than {CALIBRATE_MIN:g} s: "
                "start the first fault later or give detection.calibrate = [t0, t1] or "
                "detection.scale and fhat_scale"
            )
        return t0, t1
    if not isinstance(raw, list) or len(raw) != 2:
        raise FTCError(
            f"detection.calibrate={raw!r} must be [t0, t1] (a fault-free window, s), true or false"
        )
    t0, t1 = (float(number(f"detection.calibrate[{i}]", v, nonnegative=True))
              for i, v in enumerate(raw))  # fmt: skip
    if not t0 < t1 <= duration or t1 - t0 < CALIBRATE_MIN:
        raise FTCError(
            f"detection.calibrate=[{t0:g}, {t1:g}] must satisfy 0 <= t0 < t1 <= duration "
            f"({duration:g}) and t1 - t0 >= {CALIBRATE_MIN:g} s"
        )
    for key, a, b in faults:
        if a < t1 and b > t0:
            raise FTCError(
                f"detection.calibrate=[{t0:g}, {t1:g}] overlaps {key} (acting from {a:g} s): "
                "the scales must come from fault-free data"
            )
    return t0, t1


def check_detection_metric(where: str, metric: str, scored: bool) -> None:
    """Refuse a criterion on a detection metric of a run that is not scored."""
    if metric in DETECTION_METRICS and not scored:
        raise FTCError(
            f"{where}={metric!r} needs a [detection] table or a [[sensor_fault]] "
            "(the run is not scored otherwise)"
        )
