"""Hostile input: every input class fuzzed through the real CLI.

Every case is a mutation of a valid file: the shipped scenarios (``validation/paper``) and
campaign (``validation/campaigns/smoke.toml``), a parameters file of Table 1, the printed
gains (``ftc.control.gains.paper_gains``) and a small recording. Listed mutations (wrong types,
booleans and strings for numbers, NaN and infinities, huge sizes, subnormals, non-UTF-8
bytes, deep nesting, path-like names) are followed by a seeded random generator of type
flips and unknown keys. Each case runs ``ftc.cli.main`` and must give exit status 2,
exactly one line ``ftc <command>: error: ...`` on stderr naming the file (and the key),
nothing on stdout, and no file written: ``--out`` stays absent and the temporary
directory holds exactly what it held before. Bad input fails before any simulation, so
the whole file runs in seconds; a few cases run the console script as a subprocess (a
FIFO would block a reader that opened it: the timeout turns that into a failure).
"""

from __future__ import annotations

import json
import math
import os
import random
import shutil
import subprocess
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from ftc.cli import main
from ftc.control.gains import paper_gains
from ftc.io.recording_reader import DECODE_BYTES_PER_FILE_BYTE
from ftc.model.params import NONNEGATIVE, Params
from ftc.resources import VALIDATION_DIR
from ftc.sim.runsize import memory_limit

FTC = Path(sys.executable).with_name("ftc")
SEED = 20260510
PAPER = sorted((VALIDATION_DIR / "paper").glob("*.toml"))
TARGET = "c_fault_ftc_design"  # the scenario the listed mutations edit

Mutation = Callable[[dict[str, Any]], Any]


# --------------------------------------------------------------------------------------
# Writing mutated files and running the CLI
# --------------------------------------------------------------------------------------


def toml_key(k: str) -> str:
    bare = k and all(c.isalnum() or c in "_-" for c in k) and k.isascii()
    return k if bare else json.dumps(k)


def toml_value(v: Any) -> str:
    """``v`` as a TOML value (tables and arrays inline)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        return ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string (\uXXXX escapes included)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{toml_key(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml_dumps(data: dict[str, Any]) -> str:
    return "".join(f"{toml_key(k)} = {toml_value(v)}\n" for k, v in data.items())


def nested(depth: int) -> Any:
    v: Any = 1.0
    for _ in range(depth):
        v = [v]
    return v


def deep_text(key: str, depth: int) -> str:
    return f"{key} = {'[' * depth}1{']' * depth}\n"


def snapshot(root: Path) -> set[str]:
    return {str(p.relative_to(root)) for p in root.rglob("*")}


def write(path: Path, content: Any) -> Path:
    """``content``: bytes (raw), str (text) or a mapping (TOML)."""
    if isinstance(content, bytes):
        path.write_bytes(content)
    elif isinstance(content, str):
        path.write_text(content)
    else:
        path.write_text(toml_dumps(content))
    return path


@pytest.fixture
def cli(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch
) -> Callable[..., str]:
    """``cli(argv, *fragments)`` runs ``ftc argv`` in an empty working directory and checks
    the contract; the error line is returned."""
    cwd = tmp_path / "cwd"
    cwd.mkdir()
    monkeypatch.chdir(cwd)

    def run(argv: list[str], *fragments: str) -> str:
        before = snapshot(tmp_path)
        outside = Path("/tmp/x.parquet").exists(), Path("/tmp/x.rrd").exists()
        rc = main(argv)
        cap = capsys.readouterr()
        lines = cap.err.splitlines()
        assert rc == 2, (argv, rc, cap.err[-2000:])
        assert len(lines) == 1 and lines[0].startswith(f"ftc {argv[0]}: error: "), cap.err
        assert cap.out == "", cap.out
        assert snapshot(tmp_path) == before  # nothing written, --out not even created
        assert (Path("/tmp/x.parquet").exists(), Path("/tmp/x.rrd").exists()) == outside
        for f in fragments:
            assert f in lines[0], (f, lines[0])
        return lines[0]

    return run


def flip(v: Any, rng: random.Random) -> Any:
    """A value of the wrong type (or a number no key accepts) in place of ``v``."""
    if isinstance(v, bool):
        return rng.choice([1, "true", 1.5])
    if isinstance(v, int | float):
        return rng.choice(["1.0", True, False, math.nan, -math.inf, {}, 5e-324])
    if isinstance(v, str):
        return rng.choice([1, True, 2.5, [], {}])
    raise TypeError(v)


def leaves(data: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Paths of every scalar in a parsed TOML/JSON document."""
    if isinstance(data, dict):
        return [p for k, v in data.items() for p in leaves(v, (*path, k))]
    if isinstance(data, list):
        return [p for i, v in enumerate(data) for p in leaves(v, (*path, i))]
    return [path]


def tables(data: Any, path: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
    """Paths of every table (dict) in a parsed document, the top level included."""
    if isinstance(data, dict):
        return [path] + [p for k, v in data.items() for p in tables(v, (*path, k))]
    if isinstance(data, list):
        return [p for i, v in enumerate(data) for p in tables(v, (*path, i))]
    return []


def get(data: Any, path: tuple[Any, ...]) -> Any:
    for k in path:
        data = data[k]
    return data


def put(data: Any, path: tuple[Any, ...], value: Any) -> None:
    get(data, path[:-1])[path[-1]] = value


def random_mutations(data: dict[str, Any], n: int, seed: int) -> list[tuple[str, Mutation, str]]:
    """``n`` seeded mutations of ``data``: (id, mutation, the key the error must name)."""
    rng = random.Random(seed)
    out: list[tuple[str, Mutation, str]] = []
    for i in range(n):
        if i % 4 == 3:  # an unknown key in a random table
            at = rng.choice(tables(data))

            def mutate(d: dict[str, Any], at: tuple[Any, ...] = at) -> None:
                get(d, at)["bogus_key"] = 1

            out.append((f"r{i}-unknown-{'.'.join(map(str, at)) or 'top'}", mutate, "bogus_key"))
            continue
        path = rng.choice(leaves(data))
        bad = flip(get(data, path), rng)
        key = str(next(k for k in reversed(path) if isinstance(k, str)))

        def mutate(d: dict[str, Any], path: tuple[Any, ...] = path, bad: Any = bad) -> None:
            put(d, path, bad)

        out.append((f"r{i}-{'.'.join(map(str, path))}={bad!r}", mutate, key))
    return out


# --------------------------------------------------------------------------------------
# Scenarios: ftc validate on the paper suite with one file mutated
# --------------------------------------------------------------------------------------


def _name(v: Any) -> Mutation:
    return lambda d: d.__setitem__("name", v)


def _fault(**f: Any) -> Mutation:
    return lambda d: d.__setitem__("fault", [f])


def _sensor_table(**f: Any) -> dict[str, Any]:
    return {"sensor_fault": [{"type": "bias", **f}]}


def _sensor(**f: Any) -> Mutation:
    return lambda d: d.update(_sensor_table(**f))


def _criterion(**c: Any) -> Mutation:
    return lambda d: d.__setitem__("criteria", [c])


SCENARIO_CASES: list[tuple[str, Mutation, str]] = [
    # item 1: names that would place files anywhere
    ("name-abs", _name("/tmp/x"), "name="),
    ("name-up", _name("../x"), "name="),
    ("name-sub", _name("a/b"), "name="),
    ("name-empty", _name(""), "name="),
    ("name-dotdot", _name(".."), "name="),
    ("name-nul", _name("a\0b"), "name="),
    ("name-newline", _name("a\nb"), "name="),
    ("name-long", _name("x" * 129), "name="),
    ("name-space", _name("a b"), "name="),
    ("name-number", _name(7), "name="),
    # item 4: types, edges of the float range, sizes
    ("duration-string", lambda d: d.update(duration="60"), "duration"),
    ("duration-bool", lambda d: d.update(duration=True), "duration"),
    ("duration-nan", lambda d: d.update(duration=math.nan), "duration"),
    ("duration-inf", lambda d: d.update(duration=math.inf), "duration"),
    ("duration-1e308", lambda d: d.update(duration=1e308), "duration"),
    ("duration-1e6", lambda d: d.update(duration=1e6), "of memory"),
    ("dt-1e-12", lambda d: d.update(dt=1e-12), "steps"),
    ("dt-subnormal", lambda d: d.update(dt=5e-324), "dt"),
    ("dt-zero", lambda d: d.update(dt=0.0), "dt"),
    ("seed-negative", lambda d: d.update(seed=-1), "seed"),
    ("seed-float", lambda d: d.update(seed=1.5), "seed"),
    ("seed-bool", lambda d: d.update(seed=True), "seed"),
    ("record_every-zero", lambda d: d.update(record_every=0), "record_every"),
    ("record_every-huge", lambda d: d.update(record_every=10**9), "record_every"),
    ("plant-string", lambda d: d.update(plant={"Jm": "1.0"}), "Jm"),
    ("plant-bool", lambda d: d.update(plant={"m": True}), "m"),
    ("plant-1e308", lambda d: d.update(plant={"k": 1e308}), "k"),
    ("plant-subnormal", lambda d: d.update(plant={"Jm": 5e-324}), "Jm"),
    ("plant-nan", lambda d: d.update(plant={"Ktau": math.nan}), "Ktau"),
    ("plant-mujoco", lambda d: d.update(plant={"Jl": 0.2040 * 0.0155**2 * (1 + 1e-14)}), "plant"),
    ("plant_scale-inf", lambda d: d.update(plant_scale={"k": math.inf}), "k"),
    ("controller-number", lambda d: d.update(controller=5), "controller"),
    ("enabled-int", lambda d: d["controller"].update(enabled=1), "controller.enabled"),
    ("gains-number", lambda d: d["controller"].update(gains=1), "controller.gains"),
    ("gains-nul", lambda d: d["controller"].update(gains="a\0b"), "controller.gains"),
    ("gains-device", lambda d: d["controller"].update(gains="/dev/zero"), "controller.gains"),
    ("gains-long", lambda d: d["controller"].update(gains="g" * 5000), "controller.gains"),
    ("integrator", lambda d: d.update(integrator="rk4"), "integrator"),
    ("input-string", lambda d: d.update(input={"amplitude": "0.1"}), "input.amplitude"),
    ("input-step-late", lambda d: d.update(input={"type": "step", "start": 70.0}), "input.start"),
    ("disturbance-std", lambda d: d["disturbance"].update(std=-1.0), "disturbance.std"),
    ("disturbance-period", lambda d: d["disturbance"].update(period=1e308), "period"),
    ("noise-length", lambda d: d.update(noise={"std": [0.1]}), "noise.std"),
    ("noise-nan", lambda d: d.update(noise={"std": math.nan}), "noise.std"),
    ("voltage-zero", lambda d: d.update(actuator={"voltage_limit": 0.0}), "voltage_limit"),
    ("window-after-run", lambda d: d.update(metrics={"window_start": 59.9995}), "window_start"),
    ("description-table", lambda d: d.update(description={"a": 1}), "description"),
    ("unknown-key", lambda d: d.update(durration=5.0), "durration"),
    ("deep-nesting", lambda d: d.update(description=nested(40)), "nested"),
    # item 5: faults and inputs that can never act, criteria checked up front
    ("fault-no-value", _fault(type="step", start=1.0), "fault[0]"),
    ("fault-late", _fault(type="step", start=70.0, value=0.1), "fault[0].start"),
    ("fault-end", _fault(type="step", start=5.0, end=90.0, value=0.1), "fault[0].end"),
    ("fault-no-step", _fault(type="step", start=59.9995, value=0.1), "no control step"),
    ("fault-bool", _fault(type="step", value=True), "fault[0].value"),
    ("fault-string", _fault(type="bias", value="0.1"), "fault[0].value"),
    ("fault-subnormal", _fault(type="step", value=5e-324), "fault[0].value"),
    ("fault-rho", _fault(type="loss", rho=1.5), "fault[0].rho"),
    ("fault-loss-no-rho", _fault(type="loss"), "fault[0]"),
    ("fault-number", lambda d: d.update(fault=1), "fault"),
    ("fault-array-of-number", lambda d: d.update(fault=[1]), "fault"),
    ("criterion-unknown", _criterion(metric="track_rms.theta", max=1.0), "criteria[0].metric"),
    (
        "criterion-mismatch-decimated",
        lambda d: d.update(
            record_every=10, criteria=[{"metric": "mismatch.shadow_rms.theta_l", "max": 1.0}]
        ),
        "record_every",
    ),
    (
        "criterion-self",
        _criterion(metric="track_rms.theta_l", max=1.0, relative_to=TARGET),
        "criteria[0].relative_to",
    ),
    (
        "criterion-missing-run",
        _criterion(metric="track_rms.theta_l", max=1.0, relative_to="nobody"),
        "criteria[0].relative_to",
    ),
    ("criterion-bool", _criterion(metric="effort_rms", max=True), "criteria[0].max"),
    ("criterion-note", _criterion(metric="effort_rms", max=1.0, note=5), "criteria[0].note"),
    (
        "duplicate-name",
        lambda d: d.update(name="b_fault_no_ftc", criteria=[]),
        "two scenarios are named",
    ),
    # conditional triggers: code and unknown names refused, the offending token named
    ("when-import", _fault(type="bias", value=0.1, when="__import__('os') > 0"), "__import__"),
    ("when-attribute", _fault(type="bias", value=0.1, when="theta_l.real > 0"), "theta_l.real"),
    ("when-lambda", _fault(type="bias", value=0.1, when="(lambda: 1)() > 0"), "lambda"),
    ("when-subscript", _fault(type="bias", value=0.1, when="theta_l[0] > 0"), "theta_l[0]"),
    ("when-name", _fault(type="bias", value=0.1, when="speed > 1"), "'speed'"),
    ("when-call", _fault(type="bias", value=0.1, when="exec('1') > 0"), "exec"),
    ("when-not-logical", _fault(type="bias", value=0.1, when="abs(theta_l)"), "fault[0].when"),
    ("when-syntax", _fault(type="bias", value=0.1, when="theta_l >"), "fault[0].when"),
    ("when-number", _fault(type="bias", value=0.1, when=5), "fault[0].when"),
    ("when-long", _fault(type="bias", value=0.1, when="t > 0" + " or t > 0" * 40), "longer"),
    ("until-alone", _fault(type="bias", value=0.1, until="t > 1"), "fault[0].until"),
    ("repeat-bad", _fault(type="bias", value=0.1, when="t > 1", repeat="twice"), "fault[0].repeat"),
    # sensor faults and detection
    ("sensor-channel", _sensor(type="bias", channel="x", value=0.1), "sensor_fault[0].channel"),
    (
        "sensor-partial",
        lambda d: d.update(outputs="partial", **_sensor_table(channel="omega_l", value=0.1)),
        "not a measured output",
    ),
    ("sensor-no-value", _sensor(type="bias", channel="theta_l"), "sensor_fault[0]"),
    ("sensor-mode", _sensor(type="dropout", channel="theta_l", mode="zero"), ".mode"),
    ("sensor-std", _sensor(type="noise", channel="theta_l", std=-1.0), "sensor_fault[0].std"),
    ("sensor-late", _sensor(type="stuck", channel="theta_l", start=70.0), ".start"),
    ("sensor-when", _sensor(type="stuck", channel="theta_l", when="globals() > 0"), "globals"),
    ("sensor-key", _sensor(type="stuck", channel="theta_l", slope=1.0), "'slope'"),
    ("detection-threshold", lambda d: d.update(detection={"threshold": 0.0}), ".threshold"),
    ("detection-scale", lambda d: d.update(detection={"scale": [1.0]}), "detection.scale"),
    ("detection-persist", lambda d: d.update(detection={"persist": 1e-5}), "detection.persist"),
    ("detection-key", lambda d: d.update(detection={"thresh": 1.0}), "thresh"),
    ("calibrate-shape", lambda d: d.update(detection={"calibrate": [1.0]}), "detection.calibrate"),
    ("calibrate-text", lambda d: d.update(detection={"calibrate": "yes"}), "detection.calibrate"),
    ("calibrate-nan", lambda d: d.update(detection={"calibrate": [0.0, math.nan]}),
     "detection.calibrate[1]"),
    ("calibrate-negative", lambda d: d.update(detection={"calibrate": [-1.0, 2.0]}),
     "detection.calibrate[0]"),
    ("calibrate-short", lambda d: d.update(detection={"calibrate": [0.0, 0.5]}), "t1 - t0"),
    ("calibrate-order", lambda d: d.update(detection={"calibrate": [3.0, 2.0]}), "t0 < t1"),
    ("calibrate-late", lambda d: d.update(detection={"calibrate": [1.0, 70.0]}), "duration"),
    ("calibrate-fault", lambda d: d.update(detection={"calibrate": [5.0, 15.0]}), "fault[0]"),
    (
        "calibrate-default-short",
        lambda d: d.update(controller={"gains": "design", "period": 0.005}, detection={},
                           fault=[{"type": "bias", "value": 0.1, "start": 1.5}]),  # fmt: skip
        "fault-free stretch",
    ),
    ("criterion-detection", _criterion(metric="detection.delay", max=1.0), "[detection]"),
]
SCENARIO_RAW: list[tuple[str, Callable[[str], bytes], str]] = [
    ("non-utf8", lambda t: t.replace('name = "', 'name = "\xff', 1).encode("latin-1"), "UTF-8"),
    ("non-utf8-comment", lambda t: b"# \xfe\xff\n" + t.encode(), "UTF-8"),
    ("nul-byte", lambda t: t.encode() + b"\x00\n", "TOML"),
    ("deep-raw", lambda t: (t + deep_text("description", 5000)).encode(), "nested"),
    ("not-toml", lambda t: b"duration = = 1\n", "malformed TOML"),
]


@pytest.fixture
def suite(tmp_path: Path) -> Path:
    d = tmp_path / "suite"
    d.mkdir()
    for p in PAPER:
        shutil.copy(p, d / p.name)
    return d


def _scenario_data(name: str) -> dict[str, Any]:
    return tomllib.loads((VALIDATION_DIR / "paper" / f"{name}.toml").read_text())


@pytest.mark.parametrize(
    ("case", "mutate", "key"), SCENARIO_CASES, ids=[c[0] for c in SCENARIO_CASES]
)
def test_scenario_mutations(
    suite: Path, cli: Callable[..., str], case: str, mutate: Mutation, key: str
) -> None:
    data = _scenario_data(TARGET)
    mutate(data)
    target = write(suite / f"{TARGET}.toml", data)
    cli(["validate", str(suite), "--out", str(suite.parent / "out")], key, target.name)


@pytest.mark.parametrize(("case", "mutate", "key"), SCENARIO_RAW, ids=[c[0] for c in SCENARIO_RAW])
def test_scenario_bytes(
    suite: Path, cli: Callable[..., str], case: str, mutate: Callable[[str], bytes], key: str
) -> None:
    target = suite / f"{TARGET}.toml"
    write(target, mutate(target.read_text()))
    cli(["validate", str(suite), "--out", str(suite.parent / "out")], key, target.name)


@pytest.mark.parametrize("path", PAPER, ids=lambda p: p.stem)
def test_scenario_random_mutations(suite: Path, cli: Callable[..., str], path: Path) -> None:
    data = tomllib.loads(path.read_text())
    for case, mutate, key in random_mutations(data, 12, SEED + PAPER.index(path)):
        mutated = tomllib.loads(path.read_text())
        mutate(mutated)
        write(suite / path.name, mutated)
        line = cli(["validate", str(suite), "--out", str(suite.parent / "out")], path.name)
        assert key in line, (case, line)
    shutil.copy(path, suite / path.name)


@pytest.mark.parametrize(
    ("arg", "fragment"),
    [
        ("", "empty scenario path"),
        ("/dev/zero", "not a regular file"),
        ("a\0b.toml", "cannot use the path"),
        ("n" * 300 + ".toml", "cannot use the path"),
        ("missing.toml", "not found"),
    ],
    ids=["empty", "device", "nul", "too-long", "missing"],
)
def test_scenario_paths(tmp_path: Path, cli: Callable[..., str], arg: str, fragment: str) -> None:
    cli(["validate", arg, "--out", str(tmp_path / "out")], fragment)


def test_scenario_naming_a_bad_gains_file(tmp_path: Path, cli: Callable[..., str]) -> None:
    gains = tmp_path / "bad.json"
    data = paper_gains().to_json()
    data["KP"][0][0][0] = "1.0"
    gains.write_text(json.dumps(data))
    s = write(tmp_path / "s.toml", {"name": "s", "controller": {"gains": str(gains)}})
    cli(
        ["validate", str(s), "--out", str(tmp_path / "out")],
        "s.toml",
        "controller.gains",
        "bad.json",
        "'KP'",
    )


# --------------------------------------------------------------------------------------
# Campaigns: ftc campaign on a copy of the shipped smoke campaign
# --------------------------------------------------------------------------------------


def _camp(**top: Any) -> Mutation:
    return lambda d: d.update(top)


CAMPAIGN_CASES: list[tuple[str, Mutation, str]] = [
    ("name-abs", _camp(name="/tmp/x"), "name="),
    ("name-up", _camp(name="../x"), "name="),
    ("name-sub", _camp(name="a/b"), "name="),
    ("name-empty", _camp(name=""), "name="),
    ("name-nul", _camp(name="a\0b"), "name="),
    ("label-up", _camp(gains=[{"label": "../x", "gains": "paper"}]), "gains[0].label"),
    ("label-sub", _camp(gains=[{"label": "a/b", "gains": "paper"}]), "gains[0].label"),
    ("gains-device", _camp(gains=["/dev/zero"]), "gains[0]"),
    ("gains-nul", _camp(gains=["a\0b"]), "gains[0].gains"),
    ("gains-number", _camp(gains=[1]), "gains[0]"),
    ("samples-too-many", _camp(samples=10**7), "runs"),
    ("samples-2e62", _camp(samples=2**62), "runs"),
    ("samples-zero", _camp(samples=0), "samples"),
    ("samples-bool", _camp(samples=True), "samples"),
    ("samples-string", _camp(samples="12"), "samples"),
    ("seed-negative", _camp(seed=-1), "seed"),
    ("batch-huge", _camp(samples=100_000, batch_size=10**9), "of memory"),
    ("override-duration", lambda d: d["override"].update(duration=1e6), "of memory"),
    ("override-dt", lambda d: d["override"].update(dt=1e-12), "steps"),
    ("override-seed", lambda d: d["override"].update(seed=-1), "with [override]: seed=-1"),
    ("override-name", lambda d: d["override"].update(name="../x"), "[override]: name="),
    ("criterion-unknown", _camp(criteria=[{"metric": "bogus", "max": 1.0}]), "criteria[0]"),
    (
        "criterion-relative",
        _camp(criteria=[{"metric": "effort_rms", "max": 1.0, "relative_to": "smoke"}]),
        "relative_to",
    ),
    (
        "criterion-mismatch",
        _camp(criteria=[{"metric": "mismatch.shadow_rms.theta_l", "max": 1.0}]),
        "model-mismatch",
    ),
    ("record-metric", _camp(record={"metric": "bogus"}), "record.metric"),
    ("record-samples-int", _camp(record={"samples": 5}), "record.samples"),
    ("record-samples-range", _camp(record={"samples": [99]}), "record.samples[0]"),
    ("record-worst", _camp(record={"worst": -1}), "record.worst"),
    ("summary-metrics", _camp(summary={"metrics": ["bogus"]}), "summary.metrics[0]"),
    (
        "family-no-value",
        lambda d: d["fault_family"][0].update(fault=[{"type": "step", "start": 1.0}]),
        "fault_family[0].fault[0]",
    ),
    (
        "family-late",
        lambda d: d["fault_family"][0].update(fault=[{"type": "step", "start": 5.0, "value": 1}]),
        "fault_family[0].fault[0].start",
    ),
    (
        "parameter-order",
        lambda d: d["parameters"][0].update(low=1.2, high=0.8),
        "parameters[0]",
    ),
    ("parameter-name", lambda d: d["parameters"][0].update(name="mass"), "parameters[0].name"),
    ("grid-bool", lambda d: d["parameters"][2].update(values=[True, 1.1]), "values[0]"),
    (
        "grid-explosion",
        _camp(
            parameters=[
                {"name": n, "kind": "grid", "values": [0.9 + 0.01 * i for i in range(40)]}
                for n in ("Jm", "Jl", "k", "Bv", "Ktau")
            ]
        ),
        "runs",
    ),
    ("pass-rate", _camp(required_pass_rate=1.5), "required_pass_rate"),
    ("pass-rate-label", _camp(required_pass_rate={"nobody": 0.5}), "required_pass_rate"),
    ("description", _camp(description=5), "description"),
    ("unknown-key", _camp(colour=1), "colour"),
    ("deep", _camp(description=nested(40)), "nested"),
    ("base-number", _camp(base=3), "base"),
    ("base-missing", _camp(base="missing.toml"), "base"),
    ("base-device", _camp(base="/dev/zero"), "base"),
    ("base-nul", _camp(base="a\0b"), "base"),
]


@pytest.fixture
def campaign_dir(tmp_path: Path) -> Path:
    d = tmp_path / "validation"
    shutil.copytree(VALIDATION_DIR, d)
    return d / "campaigns"


def _smoke() -> dict[str, Any]:
    return tomllib.loads((VALIDATION_DIR / "campaigns" / "smoke.toml").read_text())


def _run_campaign(cli: Callable[..., str], path: Path, *fragments: str) -> str:
    out = path.parent.parent.parent / "out"
    return cli(["campaign", str(path), "--out", str(out), "--workers", "1"], *fragments)


@pytest.mark.parametrize(
    ("case", "mutate", "key"), CAMPAIGN_CASES, ids=[c[0] for c in CAMPAIGN_CASES]
)
def test_campaign_mutations(
    campaign_dir: Path, cli: Callable[..., str], case: str, mutate: Mutation, key: str
) -> None:
    data = _smoke()
    mutate(data)
    path = write(campaign_dir / "smoke.toml", data)
    _run_campaign(cli, path, key, "smoke.toml")


def test_campaign_bytes(campaign_dir: Path, cli: Callable[..., str]) -> None:
    path = campaign_dir / "smoke.toml"
    text = path.read_text()
    for raw, fragment in (
        (text.replace('name = "', 'name = "\xff', 1).encode("latin-1"), "UTF-8"),
        ((text + deep_text("description", 5000)).encode(), "nested"),
        (b"samples = = 1\n", "malformed TOML"),
    ):
        path.write_bytes(raw)
        _run_campaign(cli, path, fragment, "smoke.toml")


def test_campaign_random_mutations(campaign_dir: Path, cli: Callable[..., str]) -> None:
    data = _smoke()
    for case, mutate, key in random_mutations(data, 40, SEED):
        mutated = _smoke()
        mutate(mutated)
        path = write(campaign_dir / "smoke.toml", mutated)
        line = _run_campaign(cli, path, "smoke.toml")
        assert key in line, (case, line)


def test_campaign_base_mutation_names_both_files(campaign_dir: Path, cli: Callable[..., str]):
    base = campaign_dir.parent / "paper" / f"{TARGET}.toml"
    data = _scenario_data(TARGET)
    data["dt"] = 0.0
    write(base, data)
    _run_campaign(cli, campaign_dir / "smoke.toml", "smoke.toml", f"{TARGET}.toml", "dt=0.0")


# --------------------------------------------------------------------------------------
# Parameters files: ftc model --params, ftc certify --params
# --------------------------------------------------------------------------------------

TABLE1 = Params().to_dict()
BAD_PARAM_VALUES: list[Any] = ["0.1", True, math.nan, math.inf, -1.0, 1e308, 5e-324, 1e-12, {}, []]
PARAM_CASES = [
    (f"{name}={bad!r}", {**TABLE1, name: bad}, name)
    for name in TABLE1
    for bad in BAD_PARAM_VALUES
    if not (name in NONNEGATIVE and bad == 0)
]


@pytest.mark.parametrize(("case", "values", "key"), PARAM_CASES, ids=[c[0] for c in PARAM_CASES])
def test_parameters_values(
    tmp_path: Path, cli: Callable[..., str], case: str, values: dict[str, Any], key: str
) -> None:
    path = write(tmp_path / "p.toml", {"params": values})
    cli(["model", "--params", str(path)], "p.toml", f"parameter {key}=")


@pytest.mark.parametrize(
    ("content", "fragment"),
    [
        ({"params": {**TABLE1, "Jmm": 1.0}}, "unknown parameter 'Jmm'"),
        ({"params": 5}, "'params' must be a table"),
        ({"params": TABLE1, "extra": 1}, "unexpected top-level key 'extra'"),
        ({"Jl": 0.2040 * 0.0155**2}, "must exceed m*h^2"),
        ({"Jm": nested(40)}, "nested"),
        (deep_text("Jm", 5000), "nested"),
        (b"Jm = 0.0037 # \xff\n", "UTF-8"),
        ("Jm = = 1\n", "malformed TOML"),
    ],
    ids=["unknown", "params-value", "extra", "Jl", "deep", "deep-raw", "non-utf8", "syntax"],
)
def test_parameters_files(
    tmp_path: Path, cli: Callable[..., str], content: Any, fragment: str
) -> None:
    path = write(tmp_path / "p.toml", content)
    cli(["model", "--params", str(path)], fragment, "p.toml")
    cli(["certify", "paper", "--params", str(path)], fragment)


@pytest.mark.parametrize("arg", ["", "/dev/zero", "missing.toml", "a\0b"])
def test_parameters_paths(cli: Callable[..., str], arg: str) -> None:
    cli(["model", "--params", arg])


def test_parameters_random(tmp_path: Path, cli: Callable[..., str]) -> None:
    rng = random.Random(SEED)
    for _ in range(25):
        name = rng.choice(list(TABLE1))
        bad = flip(TABLE1[name], rng)
        path = write(tmp_path / "p.toml", {**TABLE1, name: bad})
        cli(["model", "--params", str(path)], f"parameter {name}=")


# --------------------------------------------------------------------------------------
# Gains files: ftc certify
# --------------------------------------------------------------------------------------


def _gains(mutate: Callable[[dict[str, Any]], Any]) -> dict[str, Any]:
    data = paper_gains().to_json()
    mutate(data)
    return data


def _entry(key: str, value: Any) -> Callable[[dict[str, Any]], Any]:
    def mutate(d: dict[str, Any]) -> None:
        row: Any = d[key]
        while isinstance(row[0], list):
            row = row[0]
        row[0] = value

    return mutate


GAINS_CASES: list[tuple[str, Any, str]] = [
    ("KP-string", _gains(_entry("KP", "1.0")), "'KP'"),
    ("KP-bool", _gains(_entry("KP", True)), "'KP'"),
    ("N-null", _gains(_entry("N", None)), "'N'"),
    ("L-1e308", _gains(_entry("L", 1e308)), "'L'"),
    ("Phi-subnormal", _gains(_entry("Phi", 5e-324)), "'Phi'"),
    ("KD-nan", _gains(_entry("KD", math.nan)), "'KD'"),
    ("Kf-inf", _gains(_entry("Kf", math.inf)), "'Kf'"),
    ("C-huge-int", _gains(_entry("C", 10**400)), "'C'"),
    ("KP-ragged", _gains(lambda d: d["KP"][0][0].pop()), "'KP'"),
    ("KP-empty", _gains(lambda d: d.update(KP=[])), "'KP'"),
    ("KI-empty-axis", _gains(lambda d: d.update(KI=[[[]], [[]]])), "'KI'"),
    ("sigma-bool", _gains(lambda d: d.update(sigma=True)), "'sigma'"),
    ("sigma-string", _gains(lambda d: d.update(sigma="2")), "'sigma'"),
    ("sigma-zero", _gains(lambda d: d.update(sigma=0)), "'sigma'"),
    ("sigma-subnormal", _gains(lambda d: d.update(sigma=5e-324)), "'sigma'"),
    ("sigma-1e308", _gains(lambda d: d.update(sigma=1e308)), "'sigma'"),
    ("name-number", _gains(lambda d: d.update(name=5)), "'name'"),
    ("settings-list", _gains(lambda d: d.update(settings=[1])), "'settings'"),
    ("settings-model", _gains(lambda d: d["settings"].update(model="x")), "settings.model"),
    ("settings-params", _gains(lambda d: d["settings"].update(params={"Jm": -1})), "Jm"),
    ("settings-params-str", _gains(lambda d: d["settings"].update(params={"k": "1"})), "k"),
    ("unknown-key", _gains(lambda d: d.update(bogus=1)), "'bogus'"),
    ("missing-key", _gains(lambda d: d.pop("KP")), "'KP'"),
    ("deep", _gains(lambda d: d["provenance"].update(x=nested(40))), "nested"),
    (
        "three-vertices",
        _gains(
            lambda d: [d[k].append(d[k][0]) for k in ("N", "L", "G", "Phi", "KP", "KI", "KD", "Kf")]
        ),
        "vertices",
    ),
    ("top-level-list", [1, 2], "JSON object"),
]


@pytest.mark.parametrize(("case", "data", "key"), GAINS_CASES, ids=[c[0] for c in GAINS_CASES])
def test_gains_mutations(
    tmp_path: Path, cli: Callable[..., str], case: str, data: Any, key: str
) -> None:
    path = tmp_path / "g.json"
    path.write_text(json.dumps(data))
    cli(["certify", str(path), "--export", str(tmp_path / "out.json")], key)


@pytest.mark.parametrize(
    ("raw", "fragment"),
    [
        (b'{"name": "\xff"}', "UTF-8"),
        (b"[" * 100_000 + b"]" * 100_000, "nested"),
        (b"{nope", "not valid JSON"),
        (b"", "not valid JSON"),
    ],
    ids=["non-utf8", "deep", "syntax", "empty"],
)
def test_gains_bytes(tmp_path: Path, cli: Callable[..., str], raw: bytes, fragment: str) -> None:
    path = tmp_path / "g.json"
    path.write_bytes(raw)
    cli(["certify", str(path)], fragment, "g.json")


@pytest.mark.parametrize("arg", ["", "/dev/zero", "missing.json", "a\0b"])
def test_gains_paths(cli: Callable[..., str], arg: str) -> None:
    cli(["certify", arg])


def test_gains_random(tmp_path: Path, cli: Callable[..., str]) -> None:
    good = paper_gains().to_json()
    rng = random.Random(SEED)
    paths = [p for p in leaves(good) if p[0] not in ("name", "settings", "provenance")]
    for _ in range(30):
        path = rng.choice(paths)
        data = paper_gains().to_json()
        put(data, path, flip(get(data, path), rng))
        (tmp_path / "g.json").write_text(json.dumps(data))
        cli(["certify", str(tmp_path / "g.json")], f"'{path[0]}'", "g.json")


# --------------------------------------------------------------------------------------
# Recordings: ftc inspect
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    from ftc.io.recording import write_recording
    from ftc.sim.mismatch import plant_trajectory

    rng = np.random.default_rng(3)
    traj = plant_trajectory(0.3 * rng.standard_normal(300), rng.standard_normal(300))
    path = tmp_path_factory.mktemp("rec") / "good.rrd"
    write_recording(path, traj, {"scenario": "good", "dt": 1e-3})
    return path.read_bytes()


def _rrd_mutations(data: bytes) -> list[tuple[str, bytes]]:
    n = len(data)
    return [
        ("empty", b""),
        ("text", b"not a recording\n" * 40),
        ("random", random.Random(SEED).randbytes(4096)),
        ("header-zeroed", bytes(16) + data[16:]),
        ("truncated-10", data[: n // 10]),
        ("truncated-50", data[: n // 2]),
        ("truncated-99", data[: n - 7]),
    ]


def test_recording_mutations(tmp_path: Path, cli: Callable[..., str], recording: bytes) -> None:
    for case, raw in _rrd_mutations(recording):
        path = tmp_path / f"{case}.rrd"
        path.write_bytes(raw)
        cli(["inspect", str(path)], path.name)


@pytest.mark.parametrize("arg", ["", "/dev/zero", "missing.rrd", "a\0b.rrd", "r" * 300])
def test_recording_paths(cli: Callable[..., str], arg: str) -> None:
    cli(["inspect", arg])


def test_recording_too_large_to_decode(tmp_path: Path, cli: Callable[..., str]) -> None:
    path = tmp_path / "huge.rrd"
    with path.open("wb") as fh:  # sparse: no disk used
        fh.truncate(int(memory_limit() / DECODE_BYTES_PER_FILE_BYTE) + 1)
    cli(["inspect", str(path)], "of memory")


def test_recording_random_bit_flips(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], recording: bytes
) -> None:
    """A flipped bit may land where the reader does not look (exit 0, a summary), or not
    (exit 2, one line): never a traceback, never another status. Some flips make rerun's
    Rust decoder abort its process (SIGABRT); ``ftc inspect`` decodes in a child, so that
    is exit 2 too (``tests/test_inspect.py`` has a file that always does it)."""
    rng = random.Random(SEED)
    path = tmp_path / "flipped.rrd"
    codes = []
    for _ in range(16):
        data = bytearray(recording)
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(len(data))
            data[i] ^= 1 << rng.randrange(8)
        path.write_bytes(bytes(data))
        rc = main(["inspect", str(path)])
        err = capsys.readouterr().err
        codes.append(rc)
        assert rc in (0, 2) and err.count("\n") == (rc == 2), err
    assert 2 in codes


# --------------------------------------------------------------------------------------
# The console script, and files that would block a reader
# --------------------------------------------------------------------------------------


def test_console_script_and_fifos(tmp_path: Path, suite: Path) -> None:
    fifo = tmp_path / "pipe"
    os.mkfifo(fifo)
    out = tmp_path / "out"
    data = _scenario_data(TARGET)
    data["name"] = str(tmp_path / "escape")  # an absolute path inside tmp_path
    write(suite / f"{TARGET}.toml", data)
    cases = [
        ["validate", str(suite), "--out", str(out)],
        ["validate", str(fifo), "--out", str(out)],
        ["model", "--params", str(fifo)],
        ["certify", str(fifo)],
        ["inspect", str(fifo)],
        ["campaign", str(fifo), "--out", str(out)],
    ]
    before = snapshot(tmp_path)
    for argv in cases:
        p = subprocess.run([str(FTC), *argv], capture_output=True, text=True, timeout=120)
        assert p.returncode == 2 and p.stdout == "", (argv, p.returncode, p.stderr)
        assert len(p.stderr.splitlines()) == 1 and "Traceback" not in p.stderr, p.stderr
    assert snapshot(tmp_path) == before
