"""Rerun recordings: read back with rerun's reader, atomic writes, geometry, events."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import textwrap
import time
from pathlib import Path

import mujoco
import numpy as np
import pytest

from ftc import FTCError
from ftc.io.recording import (
    TRAJECTORY_ENTITIES,
    RunMeta,
    sector_events,
    stale_temporaries,
    time_ns,
    write_recording,
)
from ftc.io.recording_reader import read_recording, recording_table
from ftc.model.params import Params
from ftc.model.plant import load_model
from ftc.model.ts import PAPER_R
from ftc.sim.mismatch import mismatch_stats, plant_trajectory
from ftc.sim.trajectory import COLUMNS, STATE

DT = 1e-3
T = 2500


def make_run(seed: int = 0, T: int = T) -> dict[str, np.ndarray]:
    """A plant trajectory with every column filled with distinct seeded values."""
    rng = np.random.default_rng(seed)
    t = np.arange(T) * DT
    u = 0.5 * np.sin(1.5 * t) + 0.2 * rng.standard_normal(T)
    d = np.repeat(rng.standard_normal(-(-T // 10)), 10)[:T]
    traj = plant_trajectory(u, d, x0=np.array([0.1, 0.0, 0.3, 0.0]))
    for s in STATE:  # reference and estimate distinct from the plant, arbitrary bits
        traj[f"ref_{s}"] = rng.standard_normal(T)
        traj[f"est_{s}"] = traj[s] + 1e-3 * rng.standard_normal(T)
        traj[f"y_{s}"] = traj[s] + 1e-4 * rng.standard_normal(T)  # a noisy measurement
    traj["u_f"] = traj["u"] + rng.standard_normal(T)
    traj["f"] = traj["u_act"] - traj["u_f"]
    traj["fhat"] = rng.standard_normal(T)
    return traj


@pytest.fixture(scope="module")
def run_and_file(tmp_path_factory):
    traj = make_run()
    series, summary = mismatch_stats(traj, Params(), DT, PAPER_R, Params().scaled({"m": 1.1}))
    meta = {
        "scenario": "unit test run",
        "dt": DT,
        "params": Params(),
        "design_params": Params().scaled({"m": 1.1}),
        "R": PAPER_R,
        "events": [(0.5, "info", "fault onset"), (1.5, "WARNING", "fault end")],
        "summary": summary,
    }
    path = tmp_path_factory.mktemp("rec") / "run.rrd"
    assert write_recording(path, traj, meta, series) == path
    return traj, series, path


def test_values_read_back_equal_the_table(run_and_file):
    traj, series, path = run_and_file
    rec = read_recording(path)
    table = recording_table(rec)
    expected_ns = np.arange(T, dtype=np.int64) * 1_000_000
    for entity, members in TRAJECTORY_ENTITIES.items():
        for name, col in members:
            times, values = table[f"{entity}/{name}"]
            assert values.dtype == np.float64
            np.testing.assert_array_equal(values, traj[col])  # float64: bit-exact
    for key, values in series.items():
        _, got = table[f"/mismatch/{key}"]
        np.testing.assert_array_equal(got, values)
    for s in rec.series.values():  # integer nanoseconds, none truncated
        np.testing.assert_array_equal(s.times_ns, expected_ns)
    assert set(table) >= {"/states/theta_l/plant", "/fault/fhat", "/control/u_act",
                          "/memberships/mu_2", "/mismatch/design/shadow/theta_l"}  # fmt: skip


def test_robot_rotations_equal_the_joint_angles_to_float32(run_and_file):
    traj, _, path = run_and_file
    rec = read_recording(path)
    table = recording_table(rec)
    robots = [(f"/robot/{b}", c) for b, c in (("rotor", "theta_m"), ("link", "theta_l"))]
    robots += [(e.replace("/robot", "/robot/reference"), f"ref_{c}") for e, c in robots]
    for entity, col in robots:  # the plant's and the reference's robot
        _, angle = table[f"{entity}/angle"]
        err = np.abs(angle - traj[col]).max()
        assert err < 5e-7, (entity, err)  # quaternions are stored as float32
        q = rec.series[(entity, "Transform3D:quaternion")].values
        assert np.all(q[:, [0, 2]] == 0.0)  # a rotation about +y only


def test_geometry_comes_from_the_mujoco_model(run_and_file):
    _, _, path = run_and_file
    rec = read_recording(path)
    m = load_model()
    for body in ("rotor", "link"):
        bid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, body)
        for g in np.flatnonzero(m.geom_bodyid == bid):
            name = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_GEOM, int(g))
            comps = rec.static[f"/robot/{body}/{name}"]
            assert "Transform3D:translation" in comps
            np.testing.assert_allclose(
                comps["Transform3D:translation"][0], m.geom_pos[g], atol=1e-7
            )
    link = rec.static["/robot/link/link"]
    assert link["Capsules3D:lengths"] == pytest.approx([0.031])
    assert link["Capsules3D:radii"] == pytest.approx([0.003])
    rotor = rec.static["/robot/rotor/rotor"]
    assert rotor["Cylinders3D:lengths"] == pytest.approx([0.008])
    assert "ViewCoordinates:xyz" in rec.static["/robot"]


def test_events_info_and_blueprint(run_and_file):
    _, _, path = run_and_file
    rec = read_recording(path)
    assert rec.events() == [(0.5, "INFO", "fault onset"), (1.5, "WARN", "fault end")]
    assert rec.name == "unit test run"
    assert rec.complete and rec.blueprints == 1
    info = rec.static["/run/info"]["TextDocument:text"][0]
    assert "unit test run" in info and "Design parameters" in info and '"design"' in info
    names = rec.static["/states/theta_l"]["SeriesLines:names"]
    assert names == ["plant [rad]", "reference [rad]", "estimate [rad]", "measured [rad]"]


def test_sector_events_are_derived_unless_given(tmp_path):
    traj = plant_trajectory(np.zeros(3000), None, x0=np.array([2.4, 0.0, 2.4, 0.0]))
    derived = sector_events(traj)
    assert derived[0] == (0.0, "WARN", "starts outside the sector |theta_l| <= pi/2")
    assert any(text == "back in the sector" for _, _, text in derived)
    p = write_recording(tmp_path / "a.rrd", traj, {"dt": DT, "events": [(1.0, "INFO", "x")]})
    assert len(read_recording(p).events()) == len(derived) + 1
    given = [(0.2, "WARN", "left the sector")]
    p = write_recording(tmp_path / "b.rrd", traj, {"dt": DT, "events": given})
    assert read_recording(p).events() == given


def test_nonfinite_rows_after_divergence_round_trip(tmp_path):
    traj = make_run(1, T=500)
    for k in traj:
        if k != "t":
            traj[k][300:] = np.nan
    p = write_recording(tmp_path / "div.rrd", traj, RunMeta(scenario="diverged", dt=DT))
    table = recording_table(read_recording(p))
    np.testing.assert_array_equal(table["/states/theta_l/plant"][1], traj["theta_l"])
    times, angle = table["/robot/link/angle"]
    assert angle.size == 300 and times[-1] == pytest.approx(0.299)  # NaN poses left out


def test_time_stamps_are_exact_integer_nanoseconds():
    t = np.arange(50_000) * 1e-3
    ns = time_ns({"t": t}, None)
    np.testing.assert_array_equal(ns, np.arange(50_000, dtype=np.int64) * 1_000_000)
    assert (np.asarray(t * 1e9).astype(np.int64) != ns).any()  # the float truncation trap
    assert (time_ns({"x": np.zeros(3)}, 0.25) == [0, 250_000_000, 500_000_000]).all()


def test_progress_exception_leaves_nothing_under_the_final_name(tmp_path):
    traj = make_run(2, T=500)
    path = tmp_path / "out" / "run.rrd"
    seen = []

    def boom(entity: str) -> None:
        seen.append(entity)
        if entity == "/control":
            raise RuntimeError("interrupted while writing")

    with pytest.raises(RuntimeError, match="interrupted"):
        write_recording(path, traj, {"dt": DT}, progress=boom)
    assert "/states/theta_l" in seen  # data had been sent before the interruption
    assert not path.exists()
    assert list(path.parent.iterdir()) == []  # the temporary file is gone too

    # an existing recording is kept intact when its replacement fails
    write_recording(path, traj, {"dt": DT, "scenario": "first"})
    before = path.read_bytes()
    with pytest.raises(RuntimeError):
        write_recording(path, traj, {"dt": DT, "scenario": "second"}, progress=boom)
    assert path.read_bytes() == before and read_recording(path).name == "first"
    assert list(path.parent.iterdir()) == [path]


def test_sigkill_mid_write_leaves_no_file_under_the_final_name(tmp_path):
    final = tmp_path / "killed.rrd"
    script = textwrap.dedent(
        f"""
        import sys, time
        import numpy as np
        from ftc.io.recording import write_recording
        T = 200_000
        rng = np.random.default_rng(0)
        traj = {{c: rng.standard_normal(T) for c in {list(COLUMNS)!r}}}
        traj["t"] = np.arange(T) * 1e-3
        def progress(entity):
            print(entity, flush=True)
            if entity == "/states/theta_l":
                time.sleep(60)  # killed here, with data handed to the writer
        write_recording({str(final)!r}, traj, {{"dt": 1e-3}}, progress=progress)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", script], stdout=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 60
        for line in proc.stdout:
            if line.strip() == "/states/theta_l" or time.monotonic() > deadline:
                break
        # the recording is encoded in memory: nothing is on disk while data is handed over
        assert stale_temporaries(tmp_path) == [] and not final.exists()
        os.kill(proc.pid, signal.SIGKILL)
    finally:
        proc.kill()
        proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert not final.exists()
    assert list(tmp_path.iterdir()) == []  # killed before its bytes were written: nothing


def test_leftover_of_a_writer_killed_while_writing_is_not_a_recording(tmp_path):
    """A writer SIGKILLed while writing the bytes leaves only its temporary file."""
    from ftc.io.recording import temporary_name

    final = tmp_path / "killed.rrd"
    good = write_recording(tmp_path / "good.rrd", make_run(2, T=500), {"dt": DT})
    data = good.read_bytes()
    good.unlink()
    leftover = temporary_name(final)
    leftover.write_bytes(data[: len(data) // 2])  # what a kill mid-write leaves
    assert stale_temporaries(tmp_path) == [leftover] and not final.exists()
    with pytest.raises(FTCError):  # the leftover is not a complete recording
        read_recording(leftover)


def test_user_errors(tmp_path):
    traj = make_run(3, T=100)
    with pytest.raises(FTCError, match="unknown recording metadata"):
        write_recording(tmp_path / "x.rrd", traj, {"scenaro": "typo"})
    bad = dict(traj, u=np.zeros(99))
    with pytest.raises(FTCError, match="one shape"):
        write_recording(tmp_path / "x.rrd", bad, {"dt": DT})
    with pytest.raises(FTCError, match="rows"):
        write_recording(tmp_path / "x.rrd", {"theta_l": np.zeros(0)}, {"dt": DT})
    assert list(tmp_path.iterdir()) == []


def test_extra_columns_and_partial_tables(tmp_path):
    traj = {"t": np.arange(10) * DT, "theta_l": np.linspace(0, 1, 10), "energy": np.ones(10)}
    p = write_recording(tmp_path / "p.rrd", traj, None)
    table = recording_table(read_recording(p))
    np.testing.assert_array_equal(table["/states/theta_l/plant"][1], traj["theta_l"])
    np.testing.assert_array_equal(table["/other/energy/energy"][1], traj["energy"])
    assert "/robot/link/angle" in table and "/robot/rotor/angle" not in table


def test_temporary_files_live_beside_the_target(tmp_path):
    assert stale_temporaries(tmp_path) == []
    (tmp_path / ".run.rrd.123.abc.rrd-partial").write_bytes(b"x")
    assert [p.name for p in stale_temporaries(tmp_path)] == [".run.rrd.123.abc.rrd-partial"]


def test_parameter_swap_changes_the_drawn_model(tmp_path):
    """The 3D view uses the model passed in (or compiled from meta.params)."""
    traj = make_run(4, T=50)
    p = write_recording(tmp_path / "m.rrd", traj, {"dt": DT, "params": Params()},
                        model=load_model(Params().scaled({"m": 2.0})))  # fmt: skip
    assert Path(p).exists()


# --------------------------------------------------------------------------------------
# Recordings that explain themselves: units, colours, errors, log10 mismatch, phases
# --------------------------------------------------------------------------------------

#: The unit of each plotted signal, from the paper's section 4.1 (angles in rad, rates in
#: rad/s, the motor input and the actuator fault in volts; u_c, the command the limit-aware
#: law sends, is a motor voltage too), written out here.
PAPER_UNITS = {"theta_m": "rad", "omega_m": "rad/s", "theta_l": "rad", "omega_l": "rad/s",
               "u": "V", "u_f": "V", "u_c": "V", "u_act": "V", "f": "V",
               "fhat": "V"}  # fmt: skip


def test_series_names_carry_units_and_colours_differ_within_each_plot(run_and_file):
    _, _, path = run_and_file
    rec = read_recording(path)
    plots = {e: c for e, c in rec.static.items() if "SeriesLines:names" in c}
    assert len(plots) >= 20
    for entity, comps in plots.items():
        names, colours = comps["SeriesLines:names"], comps["SeriesLines:colors"]
        assert len(colours) == len(names), entity
        assert len(set(colours)) == len(colours), (entity, names, colours)  # never two alike
        for name in names:
            assert name.endswith("]") and " [" in name, (entity, name)  # a unit in the name
    for state in STATE:
        want = PAPER_UNITS[state]
        assert rec.static[f"/states/{state}"]["SeriesLines:names"] == [
            f"plant [{want}]", f"reference [{want}]", f"estimate [{want}]",
            f"measured [{want}]"]  # fmt: skip
    assert rec.static["/control"]["SeriesLines:names"] == [
        "u [V]", "u_f [V]", "u_c [V]", "u_act [V]"
    ]
    assert rec.static["/errors/fault"]["SeriesLines:names"] == ["fhat - f [V]"]
    assert rec.static["/errors/tracking/rates"]["SeriesLines:names"] == [
        "omega_m [rad/s]", "omega_l [rad/s]"]  # fmt: skip


def test_errors_are_plotted_as_differences(run_and_file):
    traj, series, path = run_and_file
    table = recording_table(read_recording(path))
    for s in STATE:  # numpy's subtraction of the table's columns, bit for bit
        kind = "angles" if s.startswith("theta") else "rates"
        np.testing.assert_array_equal(
            table[f"/errors/tracking/{kind}/{s}"][1], traj[s] - traj[f"ref_{s}"]
        )
        np.testing.assert_array_equal(
            table[f"/errors/estimation/{kind}/{s}"][1], traj[f"est_{s}"] - traj[s]
        )
    np.testing.assert_array_equal(table["/errors/fault/fhat - f"][1], traj["fhat"] - traj["f"])
    # round-off mismatch is drawn as log10 of its magnitude; exact zeros at -20
    for key, values in series.items():
        got = table[f"/log10/mismatch/{key}"][1]
        with np.errstate(divide="ignore"):
            want = np.where(values == 0, -20.0, np.log10(np.abs(values)))
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12)
    plant = table["/log10/mismatch/shadow/theta_l"][1]
    assert -20 <= plant.min() and plant.max() < -12  # the plant's own model: round-off


def test_reference_robot_is_a_translucent_sleeve_and_the_plant_solid(run_and_file):
    import rerun as rr

    _, _, path = run_and_file
    rec = read_recording(path)
    sleeve = rec.static["/robot/reference/link/link"]
    link = rec.static["/robot/link/link"]
    assert sleeve["Capsules3D:radii"][0] > link["Capsules3D:radii"][0]  # drawn around it
    assert sleeve["Capsules3D:lengths"] == link["Capsules3D:lengths"]
    rgba = sleeve["Capsules3D:colors"][0]
    assert 0 < (rgba & 0xFF) < 255  # translucent (alpha is the low byte of rerun's RGBA32)
    for entity in ("/robot/link/link", "/robot/rotor/rotor", "/robot/link/link_com"):
        comps = rec.static[entity]
        fill = [v for k, v in comps.items() if k.endswith(":fill_mode")]
        assert fill == [[rr.components.FillMode.Solid.value]], entity  # not a wireframe


def test_blueprint_frames_the_robot_and_links_the_time_axes(run_and_file):
    _, _, path = run_and_file
    import rerun as rr

    reader = rr.chunk.RrdReader(path)
    (bp,) = reader.blueprints()
    comps: dict[str, object] = {}
    for chunk in reader.stream(store=bp):
        rb = chunk.to_record_batch()
        for name in rb.schema.names:
            if ":" in name:
                comps.setdefault(name, rb.column(name).to_pylist()[-1])
    eye = comps["EyeControls3D:position"][0]
    target = comps["EyeControls3D:look_target"][0]
    m = load_model()
    d = mujoco.MjData(m)
    mujoco.mj_forward(m, d)
    link_tip = d.xpos[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "link")] + [0, 0, -0.034]
    # looks from the front (-y, the hinge axis points away), at a point between the hinge
    # and the link's tip, from a distance of a few link lengths
    assert eye[1] < target[1] and link_tip[2] < target[2] < 0.0
    assert 0.05 < np.linalg.norm(np.subtract(eye, target)) < 0.3
    assert comps["TimeAxis:link"] == [rr.blueprint.components.LinkAxis.LinkToGlobal.value]


def test_phase_lanes_and_saturation_events(tmp_path):
    from ftc.io.recording import phase_lanes, saturation_events

    traj = make_run(5, T=3000)
    limit = 0.6
    traj["u_act"] = np.clip(traj["u_act"], -limit, limit)
    sat = np.abs(traj["u_act"]) >= limit
    edges = np.flatnonzero(np.diff(sat.astype(int))) + 1  # numpy's own edge list
    events = saturation_events(traj, limit)
    assert [e[0] for e in events] == list(traj["t"][edges]) and edges.size > 2
    meta = RunMeta(dt=DT, voltage_limit=limit, fault_windows=[(0.5, 1.0, "step"), (2.0, 9.0, "x")])
    lanes = phase_lanes(traj, meta.fault_windows, meta.voltage_limit)
    assert lanes["fault"] == [(0.0, "none"), (0.5, "step"), (1.0, "none"), (2.0, "x")]
    assert [t for t, _ in lanes["saturation"][1:]] == list(traj["t"][edges])
    p = write_recording(tmp_path / "s.rrd", traj, meta)
    texts = read_recording(p).texts
    times, states = texts[("/phases/fault", "StateChange:state")]
    assert list(times) == [0, 500_000_000, 1_000_000_000, 2_000_000_000]
    assert states == ["none", "step", "none", "x"]


# --------------------------------------------------------------------------------------
# Viewing recordings (decimated) and full-rate ones
# --------------------------------------------------------------------------------------


def test_viewing_recording_holds_the_full_rate_rows_at_its_times(run_and_file, tmp_path, capsys):
    from ftc.cli import main

    traj, series, full = run_and_file
    every = 10
    view = write_recording(tmp_path / "view.rrd", traj, {"dt": DT, "events": []}, series,
                           every=every)  # fmt: skip
    rows = sorted(set(range(0, T, every)) | {T - 1})  # and the run's last row
    vt, ft = recording_table(read_recording(view)), recording_table(read_recording(full))
    for entity, members in TRAJECTORY_ENTITIES.items():
        for name, col in members:
            times, values = vt[f"{entity}/{name}"]
            np.testing.assert_array_equal(values, traj[col][rows])  # the same bits
            np.testing.assert_array_equal(values, ft[f"{entity}/{name}"][1][rows])
            np.testing.assert_array_equal(np.rint(times * 1e3), rows)  # at t = k dt
    np.testing.assert_array_equal(vt["/log10/mismatch/shadow/omega_l"][1],
                                  ft["/log10/mismatch/shadow/omega_l"][1][rows])  # fmt: skip
    assert not any(k.startswith("/mismatch/") for k in vt)  # raw series: full rate only
    assert view.stat().st_size * 3 < full.stat().st_size
    for path, viewing in ((view, True), (full, False)):  # ftc inspect reads both kinds
        assert main(["inspect", str(path)]) == 0
        out = capsys.readouterr().out
        assert ("viewing recording: every 10th row" in out) is viewing
        assert ("0 .. 2.499 s" in out) and "/states/theta_l/plant" in out
    with pytest.raises(FTCError, match="every"):
        write_recording(tmp_path / "bad.rrd", traj, {"dt": DT}, every=0)


# --------------------------------------------------------------------------------------
# The paper suite's runs: fault windows, tables, sizes
# --------------------------------------------------------------------------------------

PAPER = Path(__file__).resolve().parents[1] / "validation" / "paper"
#: The fault of the paper's section 4.2 acts on 10 <= t <= 20 s and 30 <= t <= 45 s (it is
#: off between 20 and 30 s), written out here from the paper.
PAPER_FAULT_WINDOWS = ((10.0, 20.0), (30.0, 45.0))


def _toml_fault_edges(path: Path) -> list[float]:
    """Every edge of every fault window of a scenario file, read with tomllib only."""
    import tomllib

    raw = tomllib.loads(path.read_text())
    edges = []
    for f in raw.get("fault", []):
        lo, hi = f.get("start", 0.0), f.get("end", float("inf"))
        windows = PAPER_FAULT_WINDOWS if f["type"] == "paper" else ((lo, hi),)
        for a, b in windows:
            a, b = max(a, lo), min(b, hi)
            if a < b:
                edges += [a] + ([b] if b < raw["duration"] else [])
    return sorted(edges)


@pytest.fixture(scope="module")
def paper_runs():
    """The five paper scenarios run by the engine for 2 s (the batch of ``ftc validate``)."""
    import dataclasses

    from ftc.config.scenario import load_scenario
    from ftc.suite.gains import resolve_gains
    from ftc.suite.validate import run_suite

    files = sorted(PAPER.glob("*.toml"))
    assert len(files) == 5
    short = [dataclasses.replace(load_scenario(f), duration=2.0, criteria=()) for f in files]
    results, series, summaries = run_suite(short, resolve_gains(short))
    return files, results, series, summaries


def test_every_fault_window_edge_of_the_paper_scenario_is_an_event(paper_runs, tmp_path):
    """The scenario's schedule, a 60 s trajectory in its run result: events and lane."""
    import dataclasses

    from ftc.config.scenario import load_scenario
    from ftc.suite.outputs import write_run_files

    files, results, series, summaries = paper_runs
    path = PAPER / "d_fault_ftc_paper_printed.toml"
    want = _toml_fault_edges(path)
    assert want == [10.0, 20.0, 30.0, 45.0]
    r = results[files.index(path)]
    s = load_scenario(path)
    T = 6000  # 60 s at 10 ms: only the run's time matters to the schedule
    traj = {k: np.resize(v, T) for k, v in r.recorded_trajectory().items()}
    traj["t"] = np.arange(T) * 0.01
    full = dataclasses.replace(r, scenario=s, trajectory=traj)
    files_written = write_run_files(full, {}, {}, tmp_path, "d")
    rec = read_recording(tmp_path / files_written["recording"])
    faults = [(t, text) for t, _, text in rec.events() if text.startswith("fault")]
    assert [t for t, _ in faults] == want
    assert [x.split(":")[0] for _, x in faults] == ["fault onset", "fault end"] * 2
    times, states = rec.texts[("/phases/fault", "StateChange:state")]
    assert list(times / 1e9) == [0.0, *want]
    assert states == ["none", "paper", "none", "paper", "none"]


def test_trajectory_tables_round_trip_bit_exactly(paper_runs, tmp_path):
    import pyarrow.parquet as pq

    from ftc.io.report import read_trajectory, write_trajectory

    _, results, _, _ = paper_runs
    for r in results:
        engine = r.recorded_trajectory()  # the engine's own arrays
        path = tmp_path / f"{r.scenario.name}.parquet"
        write_trajectory(path, engine)
        back = read_trajectory(path)
        assert set(back) == set(COLUMNS)
        for col in COLUMNS:
            a = np.ascontiguousarray(engine[col], dtype=np.float64)
            assert back[col].dtype == np.float64
            np.testing.assert_array_equal(back[col].view(np.uint64), a.view(np.uint64))
        meta = pq.ParquetFile(path).metadata.row_group(0)
        for i in range(meta.num_columns):
            col = meta.column(i)
            assert col.compression == "ZSTD" and "BYTE_STREAM_SPLIT" in col.encodings


def test_default_suite_outputs_fit_in_60_mb(paper_runs, tmp_path):
    """The paper suite's outputs, its per-run files extrapolated to the suite's 60 s.

    A run's table and recording are a fixed part (geometry, layout, footers) plus a cost
    per row: both measured by writing every 2 s run twice, whole and its first half. The
    suite's rows come from the scenario files (duration / dt), read with tomllib.
    """
    import dataclasses
    import tomllib

    from ftc.suite.outputs import write_run_files, write_validation
    from ftc.suite.validate import judge

    files, results, series, summaries = paper_runs
    report = write_validation(tmp_path, results, judge(results), series, summaries)
    assert len(report["figures"]) == 6
    half = tmp_path / "half"
    total = 0.0
    for f, r, ser, summ in zip(files, results, series, summaries, strict=True):
        raw = tomllib.loads(f.read_text())
        n = len(r.recorded_trajectory()["t"])
        cut = dataclasses.replace(r, trajectory={k: v[: n // 2] for k, v in r.trajectory.items()})
        write_run_files(cut, {k: v[: n // 2] for k, v in ser.items()}, summ, half, r.scenario.name)
        for ext in (".parquet", ".rrd"):
            whole = (tmp_path / f"{r.scenario.name}{ext}").stat().st_size
            part = (half / f"{r.scenario.name}{ext}").stat().st_size
            per_row = (whole - part) / (n - n // 2)
            total += whole + per_row * (round(raw["duration"] / raw["dt"]) - n)
    others = [p for p in tmp_path.iterdir() if p.is_file() and p.suffix not in (".parquet", ".rrd")]
    total += sum(p.stat().st_size for p in others)  # report, JUnit, figures
    print(f"estimated default-suite outputs: {total / 1e6:.1f} MB")
    assert total <= 60e6, f"{total / 1e6:.1f} MB"


def test_validate_writes_viewing_recordings_unless_asked_for_full_rate(tmp_path, capsys):
    from ftc.cli import main

    (tmp_path / "short.toml").write_text(
        'name = "short"\nduration = 0.5\ndt = 0.001\nseed = 1\n'
        '[controller]\ngains = "paper"\nobserver = "corrected"\n'
        "[metrics]\nwindow_start = 0.1\n"
        '[[criteria]]\nmetric = "track_rms.theta_l"\nmax = 1.0\n'
    )
    import pyarrow.parquet as pq

    rows = {}
    for flag in ([], ["--full-rate-recordings"]):
        out = tmp_path / ("full" if flag else "view")
        assert main(["validate", str(tmp_path / "short.toml"), "--out", str(out),
                     "--no-figures", *flag]) == 0  # fmt: skip
        table = recording_table(read_recording(out / "short.rrd"))
        rows[bool(flag)] = table["/states/theta_l/plant"][0].size
        assert pq.read_metadata(out / "short.parquet").num_rows == 500  # every row, always
    capsys.readouterr()
    assert rows == {False: 51, True: 500}  # rows 0, 10, ..., 490 and 499; every row
