"""Network endpoints fail fast, a killed campaign leaves no process behind, and output
directories are never silently mixed.

Real processes throughout: the CLI as a subprocess, tiny socket servers on 127.0.0.1 that
are not Dask, a real Dask ``LocalCluster``, real MuJoCo runs.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path

import psutil
import pytest

from ftc import FTCError, OutputError
from ftc.campaign.scheduler import parse_address
from ftc.cli import main
from ftc.control.gains import paper_gains, save_gains
from ftc.files.outdir import LOCK, MANIFEST, Owner, claim, owner_of

#: --connect-timeout of the endpoint tests [s], and what the CLI may add to it (start-up,
#: reading the campaign file, a loaded shared machine).
TIMEOUT, MARGIN = 2.0, 12.0

#: A campaign of 0.3 s runs with the printed gains only (nothing to design).
CAMPAIGN = """
name = "{name}"
samples = {samples}
seed = {seed}
batch_size = 2
gains = ["paper"]

[base]
duration = {duration}
seed = 1
[base.metrics]
window_start = 0.1

[[parameters]]
name = "k"
kind = "uniform"
low = 0.9
high = 1.1

[record]
worst = 1
"""

SCENARIO = (
    'name = "{name}"\nduration = 0.2\n[controller]\ngains = "paper"\n'
    "[metrics]\nwindow_start = 0.1\n"
)


def campaign_file(d: Path, name: str = "c", samples: int = 2, seed: int = 1,
                  duration: float = 0.3) -> Path:  # fmt: skip
    p = d / f"{name}.toml"
    p.write_text(CAMPAIGN.format(name=name, samples=samples, seed=seed, duration=duration))
    return p


def scenario_file(d: Path, name: str) -> Path:
    p = d / f"{name}.toml"
    p.write_text(SCENARIO.format(name=name))
    return p


def ftc(*args: str, timeout: float = 300) -> tuple[subprocess.CompletedProcess[str], float]:
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-m", "ftc.cli", *args], capture_output=True,
                       text=True, timeout=timeout)  # fmt: skip
    return r, time.monotonic() - t0


def files_in(d: Path) -> set[str]:
    return {str(p.relative_to(d)) for p in d.rglob("*") if p.is_file()}


# --------------------------------------------------------------------------------------
# Item 6: --scheduler fails fast
# --------------------------------------------------------------------------------------


def _serve(mode: str) -> Iterator[str]:
    """A TCP server on 127.0.0.1 that is not Dask: ``garbage`` sends bytes, ``http``
    answers like an HTTP server at once, ``silent`` accepts and sends nothing, ``close``
    accepts and closes."""
    srv = socket.socket()
    srv.bind(("127.0.0.1", 0))
    srv.listen(8)
    conns: list[socket.socket] = []
    stop = threading.Event()

    def loop() -> None:
        srv.settimeout(0.1)
        while not stop.is_set():
            try:
                c, _ = srv.accept()
            except OSError:
                continue
            if mode == "garbage":
                c.sendall(bytes(range(256)) * 4)
            elif mode == "http":
                c.sendall(b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n")
            elif mode == "close":
                c.close()
                continue
            conns.append(c)

    t = threading.Thread(target=loop, daemon=True)
    t.start()
    try:
        yield f"tcp://127.0.0.1:{srv.getsockname()[1]}"
    finally:
        stop.set()
        t.join()
        for c in conns:
            c.close()
        srv.close()


@pytest.fixture(params=["garbage", "http", "silent", "close"])
def not_dask(request: pytest.FixtureRequest) -> Iterator[tuple[str, str]]:
    for address in _serve(request.param):
        yield request.param, address


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _assert_fails_fast(tmp_path: Path, address: str, fragment: str, code: int = 4) -> float:
    """A malformed address is bad input (exit 2), a well-formed one that does not work is
    the environment (exit 4)."""
    out = tmp_path / "out"
    r, elapsed = ftc("campaign", str(campaign_file(tmp_path)), "--scheduler", address,
                     "--connect-timeout", str(TIMEOUT), "--out", str(out))  # fmt: skip
    assert r.returncode == code, r.stderr
    assert r.stderr.startswith("ftc campaign: error: ") and r.stderr.count("\n") == 1, r.stderr
    assert fragment in r.stderr
    assert elapsed < TIMEOUT + MARGIN
    assert not out.exists()  # nothing written before the scheduler is confirmed
    return elapsed


@pytest.mark.parametrize(
    "address, fragment, code",
    [
        ("not an address", "is not a scheduler address", 2),
        ("tcp://host:99999", "not in 1-65535", 2),
        ("tcp://", "no host and port", 2),
        ("tcp://127.0.0.1:0", "not in 1-65535", 2),
        ("http://127.0.0.1:8786", "scheme 'http' is not supported", 2),
        ("tcp://no_such:host:1", "is not a host name", 2),
        ("tcp://nosuchhost.invalid:8786", "unknown host", 4),  # well-formed: the resolver
    ],
)
def test_malformed_scheduler_address(
    tmp_path: Path, address: str, fragment: str, code: int
) -> None:
    _assert_fails_fast(tmp_path, address, fragment, code)


def test_refused_scheduler_address(tmp_path: Path) -> None:
    _assert_fails_fast(tmp_path, f"tcp://127.0.0.1:{_free_port()}", "Connection refused")


def test_a_peer_that_is_not_dask(tmp_path: Path, not_dask: tuple[str, str]) -> None:
    mode, address = not_dask
    fragment = {
        "garbage": "not a Dask scheduler: the peer answered with bytes",
        "http": "not a Dask scheduler: the peer answered with bytes that are not Dask's "
        "protocol (b'HTTP/1.1",
        "silent": f"no answer within {TIMEOUT:g} s (waiting for the scheduler's handshake)",
        "close": "closed the connection without a Dask handshake",
    }[mode]
    elapsed = _assert_fails_fast(tmp_path, address, fragment)
    if mode == "silent":
        assert elapsed >= TIMEOUT


def test_address_syntax() -> None:
    assert str(parse_address("tcp://127.0.0.1:8786")) == "tcp://127.0.0.1:8786"
    assert str(parse_address("localhost:8786")) == "tcp://localhost:8786"  # as in Dask
    assert str(parse_address("TLS://[::1]:8786")) == "tls://[::1]:8786"
    for bad in ("", "tcp://h", "tcp://h:", "tcp://h:x", "tcp://[nothex]:1", "tcp://h:1/path",
                "inproc://h:1", "tcp://h:65536", "tcp:// h:1"):  # fmt: skip
        with pytest.raises(FTCError):
            parse_address(bad)


def test_dask_peers_that_are_not_usable_schedulers(tmp_path: Path) -> None:
    """A worker's address, and a scheduler without workers: one-line errors, in time."""
    distributed = pytest.importorskip("distributed")
    from ftc.campaign.run import run_campaign
    from ftc.config.campaign import load_campaign

    camp = load_campaign(campaign_file(tmp_path))
    out = tmp_path / "out"
    kw = {"dashboard_address": None, "host": "127.0.0.1", "processes": False, "protocol": "tcp"}
    with distributed.LocalCluster(n_workers=0, **kw) as c:
        t0 = time.monotonic()
        with pytest.raises(OutputError, match="the scheduler has no workers"):
            run_campaign(camp, out, scheduler=c.scheduler_address, connect_timeout=1.0)
        assert time.monotonic() - t0 < 1.0 + MARGIN
    with distributed.LocalCluster(n_workers=1, threads_per_worker=1, **kw) as c:
        worker = next(iter(c.scheduler_info["workers"]))
        with pytest.raises(OutputError, match="not usable as a Dask scheduler"):
            run_campaign(camp, out, scheduler=worker, connect_timeout=TIMEOUT)
    assert not out.exists()


# --------------------------------------------------------------------------------------
# Item 7: SIGKILL leaves no process behind
# --------------------------------------------------------------------------------------


def test_sigkill_of_a_campaign_leaves_no_process(tmp_path: Path) -> None:
    path = campaign_file(tmp_path, samples=24, duration=2.0)
    cmd = [sys.executable, "-m", "ftc.cli", "campaign", str(path), "--out", str(tmp_path / "o"),
           "--workers", "2", "--no-recordings", "--no-plots"]  # fmt: skip
    # its own session, so that whatever it starts can be found (and cleaned up) afterwards
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                         start_new_session=True)  # fmt: skip
    try:
        proc = psutil.Process(p.pid)
        deadline = time.monotonic() + 120
        kids: list[psutil.Process] = []
        while time.monotonic() < deadline and p.poll() is None:
            kids = proc.children(recursive=True)
            try:  # the fork server and the two workers it forked
                forked = sum("forkserver" in " ".join(k.cmdline()) for k in kids)
            except psutil.Error:
                forked = 0
            if forked >= 3:
                break
            time.sleep(0.05)
        assert p.poll() is None and len(kids) >= 3, [k.pid for k in kids]
        os.kill(p.pid, signal.SIGKILL)  # the campaign process alone, not its group
        p.wait()
        deadline = time.monotonic() + 10
        alive = kids
        while alive and time.monotonic() < deadline:
            time.sleep(0.05)
            alive = [k for k in alive if _alive(k)]
        assert not alive, [(k.pid, k.cmdline()) for k in alive if _alive(k)]
    finally:
        if p.poll() is None:
            p.kill()
        try:
            os.killpg(p.pid, signal.SIGKILL)  # nothing should be left; clean up if so
        except (ProcessLookupError, PermissionError):
            pass


def _alive(k: psutil.Process) -> bool:
    try:
        return k.is_running() and k.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


# --------------------------------------------------------------------------------------
# Item 8: outputs are never silently mixed
# --------------------------------------------------------------------------------------


def test_validate_directory_guards(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    a, b = scenario_file(tmp_path, "alpha"), scenario_file(tmp_path, "beta")
    out = tmp_path / "out"
    assert main(["validate", str(a), "--out", str(out), "--no-figures"]) in (0, 1)
    assert {"alpha.parquet", "alpha.rrd", "report.json", "junit.xml", MANIFEST} <= files_in(out)
    (out / "notes.txt").write_text("mine")
    # the same scenarios again: the run replaces its own outputs (no stale recording)
    assert main(["validate", str(a), "--out", str(out), "--no-figures", "--no-recordings"]) < 2
    assert not (out / "alpha.rrd").exists() and (out / "alpha.parquet").exists()
    capsys.readouterr()
    # another set of scenarios: refused, nothing touched
    before = {f: (out / f).read_bytes() for f in files_in(out)}
    assert main(["validate", str(b), "--out", str(out), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "holds the outputs of another run" in err
    assert "--overwrite" in err
    assert {f: (out / f).read_bytes() for f in files_in(out)} == before
    # --overwrite: the previous run's files go, the user's stay
    assert main(["validate", str(b), "--out", str(out), "--no-figures", "--overwrite"]) < 2
    assert not (out / "alpha.parquet").exists() and (out / "beta.rrd").exists()
    assert (out / "notes.txt").read_text() == "mine"
    rep = json.loads((out / "report.json").read_text())
    assert [r["name"] for r in rep["runs"]] == ["beta"]


def test_validate_into_a_directory_written_before_manifests(tmp_path: Path) -> None:
    """An older ftc's outputs (no manifest) are identified by report.json."""
    out = tmp_path / "out"
    out.mkdir()
    report = {"runs": [{"name": "old", "files": {"trajectory": "old.parquet"}}],
              "figures": ["fig3_fault_estimate.png"]}  # fmt: skip
    (out / "report.json").write_text(json.dumps(report))
    for f in ("old.parquet", "old.rrd", "junit.xml", "fig3_fault_estimate.png", "mine.parquet"):
        (out / f).write_text("x")
    s = scenario_file(tmp_path, "new")
    assert main(["validate", str(s), "--out", str(out), "--no-figures"]) == 2
    assert main(["validate", str(s), "--out", str(out), "--no-figures", "--overwrite"]) < 2
    left = files_in(out)
    assert "mine.parquet" in left  # not a file of the old run: kept
    assert not {"old.parquet", "old.rrd", "fig3_fault_estimate.png"} & left


def test_concurrent_runs_into_one_directory(tmp_path: Path) -> None:
    out = tmp_path / "out"
    path = campaign_file(tmp_path, samples=24, duration=2.0)
    cmd = [sys.executable, "-m", "ftc.cli", "campaign", str(path), "--out", str(out),
           "--workers", "1", "--no-recordings", "--no-plots"]  # fmt: skip
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and p.poll() is None:
            lock = out / LOCK
            # the lock holds its pid and the directory names its owner (written just after)
            held = lock.exists() and lock.read_text().strip() == str(p.pid)
            if held and owner_of(out) is not None:
                break
            time.sleep(0.02)
        assert p.poll() is None
        # holding its lock, the first run is paused (SIGSTOP) so that it is still in
        # progress during the checks however fast the engine is; SIGKILL ends it below
        os.kill(p.pid, signal.SIGSTOP)
        r, elapsed = ftc(*cmd[3:])
        assert r.returncode == 4 and r.stderr.count("\n") == 1, r.stderr  # the environment
        assert f"is in use by another ftc run (pid {p.pid}" in r.stderr
        v, _ = ftc("validate", str(scenario_file(tmp_path, "v")), "--out", str(out))
        assert v.returncode == 4 and "is in use by another ftc run" in v.stderr, v.stderr
        assert p.poll() is None  # the first run goes on
    finally:
        p.kill()
        p.wait()
    # the kernel released the lock with the process (SIGKILL): the directory can be claimed
    owner = owner_of(out)
    assert owner is not None and owner.command == "campaign"
    with claim(out, owner):
        pass


def test_campaign_directory_guards(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "out"
    first = campaign_file(tmp_path, "first", samples=3)
    assert main(["campaign", str(first), "--out", str(out), "--workers", "1"]) in (0, 1)
    assert any(f.startswith("worst/") for f in files_in(out))
    assert any(f.startswith("plots/") for f in files_in(out))
    (out / "notes.txt").write_text("mine")
    capsys.readouterr()
    # another campaign: refused, with or without --resume
    second = campaign_file(tmp_path, "second", samples=2, seed=9)
    for extra in ([], ["--resume"]):
        assert main(["campaign", str(second), "--out", str(out), *extra]) == 2
        err = capsys.readouterr().err
        assert "holds a different campaign (campaign first" in err and err.count("\n") == 1
    # a validation into it: refused
    assert main(["validate", str(scenario_file(tmp_path, "v")), "--out", str(out)]) == 2
    assert "holds the outputs of another run (campaign first" in capsys.readouterr().err
    # --overwrite: the first campaign's files go (worst/ and plots/ too), the user's stay
    argv = ["campaign", str(second), "--out", str(out), "--workers", "1", "--overwrite",
            "--no-recordings", "--no-plots"]  # fmt: skip
    assert main(argv) in (0, 1)
    left = files_in(out)
    assert not (out / "worst").exists() and not (out / "plots").exists(), left
    assert (out / "notes.txt").read_text() == "mine"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["campaign"] == "second" and summary["recorded"] == []
    # a user's file inside worst/ is kept (and so is worst/)
    assert main([*argv[:-2]]) in (0, 1)
    (out / "worst" / "keep.txt").write_text("mine")
    assert main(argv) in (0, 1)
    assert (out / "worst" / "keep.txt").exists()
    assert [f for f in files_in(out) if f.startswith("worst/")] == ["worst/keep.txt"]


def test_a_campaign_into_a_validation_directory(tmp_path: Path) -> None:
    out = tmp_path / "out"
    assert main(["validate", str(scenario_file(tmp_path, "v")), "--out", str(out),
                 "--no-figures"]) < 2  # fmt: skip
    path = campaign_file(tmp_path)
    with pytest.raises(FTCError, match="holds the outputs of another run .ftc validate"):
        claim(out, Owner("campaign", "fp", "campaign c"))
    r, _ = ftc("campaign", str(path), "--out", str(out), "--workers", "1")
    assert r.returncode == 2 and "holds the outputs of another run" in r.stderr


def test_certify_export_never_overwrites_its_input(tmp_path: Path) -> None:
    g = tmp_path / "g.json"
    save_gains(paper_gains(), g)
    original = g.read_bytes()
    (tmp_path / "sub").mkdir()
    (tmp_path / "link.json").symlink_to(g)
    os.link(g, tmp_path / "hard.json")
    for export in (g, tmp_path / "link.json", tmp_path / "sub" / ".." / "g.json",
                   tmp_path / "hard.json"):  # fmt: skip
        assert main(["certify", str(g), "--export", str(export)]) == 2
    assert main(["certify", str(tmp_path / "link.json"), "--export", str(g)]) == 2
    assert g.read_bytes() == original
    params = tmp_path / "p.toml"
    params.write_text("")
    assert main(["certify", str(g), "--params", str(params), "--export", str(params)]) == 2
    assert params.read_text() == ""


def test_design_out_never_overwrites_its_params_file(tmp_path: Path) -> None:
    params = tmp_path / "p.toml"
    params.write_text("k = 0.18\n")
    (tmp_path / "link.toml").symlink_to(params)
    for out in (params, tmp_path / "link.toml"):
        assert main(["design", "--params", str(params), "--out", str(out)]) == 2
    assert params.read_text() == "k = 0.18\n"
