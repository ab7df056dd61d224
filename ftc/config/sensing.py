"""The scenario keys of sensor faults, fault triggers and detection (docs/scenarios.md).

``[[sensor_fault]]`` tables (:class:`ftc.sim.sensor.SensorFaultSpec`), the ``when`` /
``until`` / ``repeat`` keys of any fault (:mod:`ftc.sim.trigger`) and the ``[detection]``
table (:class:`ftc.sim.detection.DetectionSpec`). Every error is one line naming the key.
"""

from __future__ import annotations

import math
from typing import Any

from ftc import FTCError
from ftc.config.checks import choice, number, table
from ftc.sim.detection import DETECTION_METRICS, DetectionSpec
from ftc.sim.sensor import DROPOUT_MODES, SENSOR_KEYS, SENSOR_KINDS, SensorFaultSpec
from ftc.sim.trigger import TRIGGER_KEYS, parse_trigger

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


def parse_detection(raw: Any, m: int, duration: float, dt: float) -> DetectionSpec | None:
    """The ``[detection]`` table (None when absent); ``m`` outputs."""
    if raw is None:
        return None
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
    return DetectionSpec(**kw)


def check_detection_metric(where: str, metric: str, scored: bool) -> None:
    """Refuse a criterion on a detection metric of a run that is not scored."""
    if metric in DETECTION_METRICS and not scored:
        raise FTCError(
            f"{where}={metric!r} needs a [detection] table or a [[sensor_fault]] "
            "(the run is not scored otherwise)"
        )
