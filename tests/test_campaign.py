"""Campaign files, sampling, the result store and a complete local campaign.

Real MuJoCo runs throughout (1 s scenarios); the reliability tests (SIGKILL and resume,
Dask workers killed) are in ``test_campaign_reliability.py``.
"""

from __future__ import annotations

import io
import json
import math
import subprocess
import sys
import tomllib
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest

from ftc import FTCError
from ftc.campaign.run import run_campaign
from ftc.campaign.store import RESULTS, iter_rows
from ftc.cli import main
from ftc.config.campaign import load_campaign, parse_campaign
from ftc.model.params import Params
from ftc.resources import VALIDATION_DIR

CAMPAIGNS = VALIDATION_DIR / "campaigns"
FTC = Path(sys.executable).with_name("ftc")

#: A small campaign: 1 s runs, two perturbed parameters, both gains sets.
TINY = """
name = "tiny"
samples = {samples}
seed = 3
batch_size = {batch_size}
gains = ["design", "paper"]
{extra}

[base]
duration = {duration}
seed = 1
[base.metrics]
window_start = 0.3
[[base.fault]]
type = "step"
start = 0.3
value = 0.02

[[parameters]]
name = "k"
kind = "uniform"
low = 0.8
high = 1.2

[[parameters]]
name = "m"
kind = "uniform"
low = 0.8
high = 1.2

[[criteria]]
metric = "track_rms.theta_l"
max = 0.004

[record]
worst = 1
"""


def tiny_campaign(
    directory: Path,
    samples: int = 6,
    batch_size: int = 2,
    duration: float = 1.0,
    extra: str = "",
    name: str = "tiny.toml",
) -> Path:
    """Write the tiny campaign into ``directory`` and return its path."""
    path = directory / name
    text = TINY.format(samples=samples, batch_size=batch_size, duration=duration, extra=extra)
    path.write_text(text)
    return path


def rows_by_unit(out: Path) -> dict[int, dict[str, Any]]:
    """Stored rows keyed by unit; fails if any unit appears twice in the file."""
    lines = (Path(out) / RESULTS).read_text().splitlines()
    units = [json.loads(line)["unit"] for line in lines]
    assert len(units) == len(set(units)), "a unit is stored more than once"
    return {r["unit"]: r for r in iter_rows(out)}


def quiet_run(camp, out: Path, **kw: Any):
    kw.setdefault("recordings", False)
    kw.setdefault("plots", False)
    return run_campaign(camp, out, stream=io.StringIO(), **kw)


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[int, dict]]:
    """The tiny campaign run once in this process (serial): the rows others must equal."""
    d = tmp_path_factory.mktemp("ref")
    camp = load_campaign(tiny_campaign(d))
    res = quiet_run(camp, d / "out", workers=1, recordings=True, plots=True)
    assert res.ran_batches == camp.n_batches
    return d / "out", rows_by_unit(d / "out")


# --------------------------------------------------------------------------------------
# Campaign files and sampling
# --------------------------------------------------------------------------------------


def test_shipped_campaigns_load_with_their_plans() -> None:
    rob = load_campaign(CAMPAIGNS / "robustness.toml")
    assert [g.label for g in rob.gains] == ["design", "paper"]
    assert rob.n_samples == 192 and rob.n_units == 384 and rob.base.duration == 60.0
    # the unlimited drive in two thirds of the samples, limits and a stuck actuator beside
    fams = {f.name: f.voltage_limit for f in rob.fault_families}
    assert fams == {"unlimited": None, "paper_x6_limit_0.12": 0.12, "loss_limit_0.15": 0.15,
                    "stuck_limit_0.5": 0.5}  # fmt: skip
    drawn = [rob.sample(s) for s in range(rob.n_samples)]
    assert sum(d.family == "unlimited" for d in drawn) == 128
    limited = next(u for u in range(rob.n_units) if rob.sample(rob.unit(u)[0]).voltage_limit)
    assert rob.scenario(limited).anti_windup == "back_calculation"
    assert {p.name for p in rob.parameters} == {"Jm", "Jl", "h", "m", "k", "Bv", "Ktau"}
    for p in rob.parameters:
        assert p.relative and (p.dist.kind, p.dist.low, p.dist.high) == ("uniform", 0.8, 1.2)
    assert rob.base.design_params == Params()  # the controller keeps the nominal design
    smoke = load_campaign(CAMPAIGNS / "smoke.toml")
    assert smoke.n_samples == 24  # 12 draws at each of the 2 grid points of Jm
    assert smoke.base.duration == 3.0


def test_sampling_is_a_pure_function_of_seed_and_sample_id() -> None:
    camp = load_campaign(CAMPAIGNS / "robustness.toml")
    again = load_campaign(CAMPAIGNS / "robustness.toml")
    forward = [camp.sample(s) for s in range(camp.n_samples)]
    backward = [again.sample(s) for s in reversed(range(camp.n_samples))][::-1]
    assert forward == backward
    f = np.array([[smp.factors[p.name] for p in camp.parameters] for smp in forward])
    assert f.min() >= 0.8 and f.max() <= 1.2 and f.std(axis=0).min() > 0.09
    # every parameter has its own stream: the draws are uncorrelated
    corr = np.corrcoef(f.T) - np.eye(f.shape[1])
    assert np.abs(corr).max() < 0.35
    assert len({smp.seed for smp in forward}) == camp.n_samples  # per-sample disturbance
    s0 = forward[0]
    for p in camp.parameters:
        assert getattr(s0.params, p.name) == getattr(Params(), p.name) * s0.factors[p.name]
    other = parse_campaign({**_raw(CAMPAIGNS / "robustness.toml"), "seed": 1}, str(camp.source))
    assert other.sample(0).factors != s0.factors
    sc = camp.scenario(1)  # unit 1 = sample 0 with the paper's gains
    assert sc.controller.gains == "paper" and sc.params == s0.params and sc.seed == s0.seed


def _raw(path: Path) -> dict[str, Any]:
    return tomllib.loads(path.read_text())


def test_grid_normal_and_fault_families(tmp_path: Path) -> None:
    camp = load_campaign(CAMPAIGNS / "smoke.toml")
    smp = [camp.sample(s) for s in range(camp.n_samples)]
    assert [s.factors["Jm"] for s in smp] == [0.9] * 12 + [1.1] * 12  # grid-major
    m = np.array([s.factors["m"] for s in smp])
    assert m.min() >= 0.7 and m.max() <= 1.3 and len(set(m)) == len(m)  # truncated normal
    fams = [s.family for s in smp]
    assert set(fams) == {"bias", "none"}
    for s in smp:
        if s.family == "bias":
            (f,) = s.faults
            assert f.type == "step" and 0.01 <= f.values["value"] <= 0.03 and f.start == 1.0
        else:
            assert s.faults == ()


def test_fingerprint_tracks_what_changes_results(tmp_path: Path) -> None:
    a = load_campaign(tiny_campaign(tmp_path))
    b = load_campaign(tiny_campaign(tmp_path, name="b.toml"))
    assert a.fingerprint() == b.fingerprint()
    assert a.fingerprint(["x"]) != a.fingerprint(["y"])  # the resolved gains count
    c = load_campaign(tiny_campaign(tmp_path, samples=7, name="c.toml"))
    assert c.fingerprint() != a.fingerprint()


BAD = [
    ("colour = 1", "unknown key 'colour'"),
    ("samples = 0", "samples=0 must be > 0"),
    ("samples = 2.5", "samples=2.5 is not an integer"),
    ("scenario_seed = 'each'", "scenario_seed='each'"),
    ("gains = ['design', 'design']", "two gains sets are labelled 'design'"),
    ("gains = ['nope.json']", "gains file not found: nope.json"),
    ("gains = [{label = 'x', observer = 'magic'}]", "gains[0].observer='magic'"),
    ("[[parameters]]\nname = 'mass'\nkind = 'uniform'\nlow = 1\nhigh = 2", "name='mass'"),
    ("[[parameters]]\nname = 'h'\nkind = 'beta'", "kind='beta'"),
    ("[[parameters]]\nname = 'h'\nkind = 'uniform'\nlow = 2\nhigh = 1", "low=2.0 must be < high"),
    ("[[parameters]]\nname = 'h'\nkind = 'uniform'\nlow = 1\nhigh = 2\nwidth = 3", "'width'"),
    ("[[parameters]]\nname = 'k'\nkind = 'grid'\nvalues = [1, 2]", "'k' is listed twice"),
    (
        "[[parameters]]\nname = 'Jm'\nkind = 'uniform'\nrelative = false\nlow = -1\nhigh = 1",
        "parameter Jm=",
    ),
    ("[[criteria]]\nmetric = 'track_rms.theta_l'\nmax = 1\nrelative_to = 'b'", "must be absolute"),
    ("[[criteria]]\nmetric = 'speed'\nmax = 1", "criteria[1].metric='speed'"),
    ("[record]\nsamples = [99]", "record.samples[0]=99"),
    ("[record]\nmetric = 'x'", "record.metric='x'"),
    ("[record]\nevery = 2", "record: unknown key 'every'"),
    ("[[fault_family]]\nfault = [{type = 'step', start = 1.5, value = 1}]", "outside the run"),
    ("[[fault_family]]\nfault = [{type = 'wobble'}]", "type='wobble'"),
    ("required_pass_rate = 1.5", "must lie in [0, 1]"),
    ("[override]\nduration = -1", "base: [override]: duration=-1 must be > 0"),
]


@pytest.mark.parametrize(("extra", "message"), BAD)
def test_bad_campaign_input_is_one_line_naming_the_key(
    tmp_path: Path, extra: str, message: str
) -> None:
    data = _raw(tiny_campaign(tmp_path))
    for key, v in tomllib.loads(extra).items():  # arrays of tables are appended to
        data[key] = data[key] + v if isinstance(data.get(key), list) and key != "gains" else v
    with pytest.raises(FTCError) as exc:
        parse_campaign(data, str(tmp_path / "tiny.toml"))
    assert message in str(exc.value) and "\n" not in str(exc.value)


def test_bad_base_is_named(tmp_path: Path) -> None:
    p = tmp_path / "c.toml"
    p.write_text('base = "missing.toml"\nsamples = 2\n')
    with pytest.raises(FTCError, match="base: scenario file not found: missing.toml"):
        load_campaign(p)
    p.write_text("samples = 2\n")
    with pytest.raises(FTCError, match="base: missing"):
        load_campaign(p)
    p.write_text("base = 3\nsamples = 2\n")
    with pytest.raises(FTCError, match="base must be"):
        load_campaign(p)


def test_cli_bad_input_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tiny_campaign(tmp_path, extra="colour = 1")
    assert main(["campaign", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("ftc campaign: error: ") and err.count("\n") == 1
    assert main(["campaign", str(tmp_path / "none.toml")]) == 2
    assert "campaign file not found" in capsys.readouterr().err
    good = tiny_campaign(tmp_path, name="good.toml")
    assert main(["campaign", str(good), "--workers", "2", "--scheduler", "tcp://x:1"]) == 2
    assert "exclude each other" in capsys.readouterr().err
    assert main(["campaign", str(good), "--workers", "0"]) == 2
    capsys.readouterr()
    out = tmp_path / "never"
    # a well-formed address that refuses: the environment, exit 4
    assert main(["campaign", str(good), "--scheduler", "tcp://127.0.0.1:9", "--out", str(out)]) == 4
    err = capsys.readouterr().err
    assert "cannot reach the Dask scheduler at tcp://127.0.0.1:9" in err and err.count("\n") == 1
    assert not out.exists()  # nothing written
    # the console script: no traceback, exit status 2
    p = subprocess.run([str(FTC), "campaign", str(path)], capture_output=True, text=True)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip() == f"ftc campaign: error: {path}: unknown key 'colour' " + (
        "(allowed: " + p.stderr.split("(allowed: ")[1].strip()
    )


def test_dry_run_prints_the_plan(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["campaign", str(CAMPAIGNS / "robustness.toml"), "--dry-run"]) == 0
    out = capsys.readouterr().out
    assert "192 samples x 2 gains sets (design, paper) = 384 runs of 60 s" in out


# --------------------------------------------------------------------------------------
# A complete campaign and its outputs
# --------------------------------------------------------------------------------------


def test_complete_campaign_outputs(reference: tuple[Path, dict]) -> None:
    out, rows = reference
    camp = load_campaign(out.parent / "tiny.toml")
    assert sorted(rows) == list(range(camp.n_units))
    r = rows[3]
    assert (r["sample"], r["gains"], r["batch"]) == (1, "paper", 1)
    assert set(r) >= {"seed", "factors", "plant", "metrics", "criteria", "passed", "diverged"}
    assert r["plant"]["k"] == pytest.approx(Params().k * r["factors"]["k"], rel=1e-15)
    assert r["criteria"][0]["criterion"] == "track_rms.theta_l <= 0.004"
    assert r["passed"] == (r["metrics"]["track_rms.theta_l"] <= 0.004)

    table = pq.read_table(out / "results.parquet").to_pydict()
    assert table["unit"] == list(range(camp.n_units))
    assert table["metrics.track_rms.theta_l"][3] == r["metrics"]["track_rms.theta_l"]

    s = json.loads((out / "summary.json").read_text())
    assert s["runs"] == camp.n_units and s["fingerprint"]
    for label in ("design", "paper"):
        pr = s["pass_rate"][label]
        own = [x for x in rows.values() if x["gains"] == label]
        assert pr["runs"] == len(own) and pr["passed"] == sum(x["passed"] for x in own)
        worst = max(own, key=lambda x: x["metrics"]["track_rms.theta_l"])
        assert s["worst"][label][0]["sample"] == worst["sample"]
        sens = s["sensitivity"][label]["track_rms.theta_l"]
        assert set(sens) == {"k", "m"} and -1 <= sens["k"]["pearson"] <= 1
    rec = s["recorded"]
    assert len(rec) == 2 and all((out / x["recording"]).is_file() for x in rec)
    for x in rec:  # the recorded re-run reproduces the campaign's value exactly
        stored = rows[x["unit"]]["metrics"]["track_rms.theta_l"]
        assert x["metrics"]["track_rms.theta_l"] == stored
    assert s["plots"] == ["plots/sensitivity_track_rms.theta_l.png"]
    assert (out / s["plots"][0]).stat().st_size > 10_000


def test_process_pool_equals_serial(tmp_path: Path, reference: tuple[Path, dict]) -> None:
    out, rows = reference
    camp = load_campaign(out.parent / "tiny.toml")
    quiet_run(camp, tmp_path / "pool", workers=2)
    assert rows_by_unit(tmp_path / "pool") == rows


def test_out_dir_guards(tmp_path: Path, reference: tuple[Path, dict]) -> None:
    out, rows = reference
    camp = load_campaign(out.parent / "tiny.toml")
    with pytest.raises(FTCError, match="already holds this campaign; pass --resume"):
        quiet_run(camp, out, workers=1)
    other = load_campaign(tiny_campaign(tmp_path, samples=3))
    with pytest.raises(FTCError, match="holds a different campaign"):
        quiet_run(other, out, workers=1, resume=True)
    res = quiet_run(camp, out, workers=1, resume=True)  # complete: nothing runs again
    assert res.ran_batches == 0 and res.skipped_units == camp.n_units
    assert rows_by_unit(out) == rows


def test_torn_last_line_is_dropped_and_resume_completes(
    tmp_path: Path, reference: tuple[Path, dict]
) -> None:
    out, rows = reference
    camp = load_campaign(out.parent / "tiny.toml")
    dst = tmp_path / "out"
    dst.mkdir()
    for name in ("campaign.json",):
        (dst / name).write_bytes((out / name).read_bytes())
    lines = (out / RESULTS).read_bytes().splitlines(keepends=True)
    # the first 5 rows complete, then half of the sixth (a write cut by a kill)
    (dst / RESULTS).write_bytes(b"".join(lines[:5]) + lines[5][: len(lines[5]) // 2])
    stream = io.StringIO()
    res = run_campaign(camp, dst, workers=1, resume=True, recordings=False, plots=False,
                       stream=stream)  # fmt: skip
    assert "dropped a torn last line" in stream.getvalue()
    assert res.skipped_units == 5
    assert res.ran_batches == camp.n_batches - 2  # batch 2 (units 4, 5) was incomplete
    assert rows_by_unit(dst) == rows


def test_diverging_samples_do_not_stop_the_campaign(tmp_path: Path) -> None:
    fam = (
        "[[fault_family]]\nname = 'stuck'\nfault = [{type = 'stuck', start = 0.3, value = 5.0}]\n"
        "[[fault_family]]\nname = 'none'\nfault = []\n"
    )
    camp = load_campaign(tiny_campaign(tmp_path, samples=4, batch_size=8, extra=fam))
    quiet_run(camp, tmp_path / "out", workers=1)
    rows = rows_by_unit(tmp_path / "out")
    assert len(rows) == camp.n_units
    div = [r for r in rows.values() if r["diverged"]]
    ok = [r for r in rows.values() if not r["diverged"]]
    assert div and ok  # the paper's gains wind up behind the stuck actuator; others run on
    for r in div:
        assert r["family"] == "stuck" and r["gains"] == "paper" and not r["passed"]
        assert r["diverged_at"] > 0.3 and r["metrics"]["track_rms.theta_l"] is None
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["pass_rate"]["paper"]["diverged"] == len(div)
    assert s["worst"]["paper"][0]["diverged"]  # diverged runs rank first


def test_required_pass_rate_sets_the_exit_status(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from ftc.campaign.statistics import clopper_pearson, format_rate

    path = tiny_campaign(tmp_path, samples=2, extra="required_pass_rate = { paper = 1.0 }")
    code = main(["campaign", str(path), "--out", str(tmp_path / "o"), "--workers", "1",
                 "--no-recordings", "--no-plots"])  # fmt: skip
    s = json.loads((tmp_path / "o" / "summary.json").read_text())
    pr = s["pass_rate"]["paper"]
    assert (pr["lower"], pr["upper"]) == pytest.approx(clopper_pearson(pr["passed"], 2))
    # judged on the lower bound of the 95 % interval: 100 % can never be shown (2 of 2
    # passing give 15.8 %), whatever the runs did; a warning says so before they start
    assert pr["met"] is False and s["passed"] is False and code == 1
    assert pr["attainable"] == pytest.approx(0.025**0.5)
    assert s["pass_rate"]["design"]["required"] is None
    assert s["pass_rate"]["design"]["met"] is None
    out, err = capsys.readouterr()
    assert "required_pass_rate.paper = 100 % cannot be met on 2 runs" in err
    assert f"{format_rate(pr['passed'], 2)}" in out and "NOT met (lower bound" in out
    assert "CVaR (worst 10 %)" in out and "(worst 1 of 2, higher is worse)" in out


def test_sensitivity_measures() -> None:
    from ftc.campaign.summary import sensitivity

    x = {"a": np.array([1.0, 2.0, 3.0, 4.0, math.nan]), "b": np.ones(5)}
    y = np.array([2.0, 4.0, 6.0, 8.0, 1.0])
    s = sensitivity(x, y)
    assert s["a"]["slope"] == pytest.approx(2.0) and s["a"]["pearson"] == pytest.approx(1.0)
    assert s["b"]["pearson"] is None and s["a"]["n"] == 4
    # a V-shaped dependence: invisible to the correlation, seen by eta2 and spearman_dev
    rng = np.random.default_rng(0)
    f = rng.uniform(0.8, 1.2, 400)
    noise = rng.uniform(0.8, 1.2, 400)
    v = sensitivity({"k": f, "other": noise}, np.abs(f - 1.0) + 0.01 * rng.normal(size=400),
                    {"k": 1.0, "other": 1.0})  # fmt: skip
    assert abs(v["k"]["pearson"]) < 0.15 and v["k"]["eta2"] > 0.9
    assert v["k"]["spearman_dev"] > 0.95
    assert v["other"]["eta2"] < 0.05 and abs(v["other"]["spearman_dev"]) < 0.15


# --------------------------------------------------------------------------------------
# The engine's signal windows (what keeps long, large batches flat in memory)
# --------------------------------------------------------------------------------------


def test_signal_windows_equal_whole_run_arrays_bit_for_bit() -> None:
    """ftc.suite.batch.prepare streams u, d, noise and the actuator model in windows of
    ftc.sim.engine.CHUNK steps; the run equals one on whole-run arrays exactly."""
    from dataclasses import replace

    from ftc.config.scenario import parse_scenario
    from ftc.sim.actuator import fault_arrays
    from ftc.sim.engine import CHUNK, run_batch
    from ftc.sim.signals import disturbance_signal, noise_signal, streams
    from ftc.suite.batch import prepare
    from ftc.suite.gains import resolve_gains

    base = {"duration": 2.5, "metrics": {"window_start": 0.5}}
    scen = [
        parse_scenario({**base, "name": "a", "noise": {"std": [1e-3, 0, 2e-3, 0]},
                        "disturbance": {"period": 0.007}, "actuator": {"voltage_limit": 0.15},
                        "fault": [{"type": "step", "start": 0.5, "value": 0.02}]}),
        parse_scenario({**base, "name": "b", "seed": 4, "controller": {"derivative": "ideal"},
                        "fault": [{"type": "loss", "start": 0.3, "rho": 0.5},
                                  {"type": "stuck", "start": 0.9, "end": 1.2}]}),
        parse_scenario({**base, "name": "c", "seed": 5, "controller": {"gains": "paper"},
                        "fault": [{"type": "stuck", "start": 0.5, "value": 5.0}]}),
    ]  # fmt: skip
    inp, _, _ = prepare(scen, resolve_gains(scen))
    T = scen[0].steps
    assert T > 2 * CHUNK and inp.signals is not None and inp.u is None
    t = np.arange(T) * 1e-3
    d, nz = [], []
    for s in scen:
        d_rng, n_rng = streams(s.seed)
        d.append(disturbance_signal(s.disturbance, t, d_rng, 1))
        n = noise_signal(np.asarray(s.noise_std), T, n_rng)
        nz.append(np.zeros((T, 4)) if n is None else n)
    whole = replace(
        inp, signals=None, u=np.stack([s.input.evaluate(t) for s in scen]), d=np.stack(d),
        noise=np.stack(nz), actuator=fault_arrays([list(s.faults) for s in scen], t,
                                                  np.array([s.voltage_limit for s in scen])),
    )  # fmt: skip
    a = run_batch(inp, record=True)
    inp2, _, _ = prepare(scen, resolve_gains(scen))
    b = run_batch(replace(whole, plant=inp2.plant), record=True)
    assert np.isnan(a.diverged_at[:2]).all() and a.diverged_at[2] > 0.5
    for ma, mb in zip(a.metrics, b.metrics, strict=True):
        assert ma.keys() == mb.keys()
        assert all(ma[k] == mb[k] or (math.isnan(ma[k]) and math.isnan(mb[k])) for k in ma)
    for k in a.trajectory:
        np.testing.assert_array_equal(a.trajectory[k], b.trajectory[k])
    again = run_batch(inp, record=False)  # the windows start again from step 0
    for ma, mc in zip(a.metrics, again.metrics, strict=True):
        assert all(ma[k] == mc[k] or (math.isnan(ma[k]) and math.isnan(mc[k])) for k in ma)


def test_batch_on_one_model_equals_rollout_over_many() -> None:
    """The engine steps a batch on one MuJoCo model with per-simulation parameter fields;
    each scenario's trajectory equals a rollout over its own compiled model, bit for bit."""
    from ftc.model.plant import BatchPlant, PlantSettings, fullphysics_from_x, load_model

    rng = np.random.default_rng(2)
    names = ("Jm", "Jl", "h", "m", "k", "Bv", "Ktau", "g")
    params = [Params().scaled({n: float(rng.uniform(0.8, 1.2)) for n in names}) for _ in range(6)]
    models = [load_model(p, PlantSettings("RK4" if i % 3 else "Euler")) for i, p in
              enumerate(params)]  # fmt: skip
    plant = BatchPlant(models, method="rollout")
    stepper = BatchPlant(models)
    assert stepper.mode == "expanded" and plant.mode == "rollout"
    a = b = fullphysics_from_x(rng.normal(0.0, 0.3, (6, 4)))
    for _ in range(300):
        u, q = rng.normal(0, 0.5, 6), rng.normal(0, 1e-3, (6, 2))
        a, b = plant.step(a, u, q), stepper.step(b, u, q)
        np.testing.assert_array_equal(a, b)
    assert np.abs(a[:, 1:]).max() > 1e-3  # it moved


def test_a_run_gives_the_same_bits_alone_or_in_another_batch(reference) -> None:
    from ftc.campaign.executors import run_task
    from ftc.campaign.run import make_task, resolve_gain_sets

    out, rows = reference
    camp = load_campaign(out.parent / "tiny.toml")
    gains = resolve_gain_sets(camp)
    task = make_task(camp, 1, gains)  # units 2, 3 of batch 1, alone and mixed with batch 4
    other = make_task(camp, 4, gains)
    for t in ([task], [replace_units(task, [0]), replace_units(task, [1])],
              [merge(other, task)]):  # fmt: skip
        for res in (run_task(x) for x in t):
            for r in res.rows:
                assert json.loads(dumps(r)) == rows[r["unit"]] | {"batch": r["batch"]}


def replace_units(task, keep: list[int]):
    from dataclasses import replace

    return replace(task, units=tuple(task.units[i] for i in keep),
                   scenarios=tuple(task.scenarios[i] for i in keep),
                   gains=tuple(task.gains[i] for i in keep))  # fmt: skip


def merge(a, b):
    from dataclasses import replace

    return replace(a, units=a.units + b.units, scenarios=a.scenarios + b.scenarios,
                   gains=a.gains + b.gains)  # fmt: skip


def dumps(row: dict[str, Any]) -> str:
    from ftc.campaign.store import dumps_row

    return dumps_row(row)
