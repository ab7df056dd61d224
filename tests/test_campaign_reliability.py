"""Campaign reliability: SIGKILL and --resume, dead local workers, Dask (equality, worker
killed mid-campaign). Real processes, a real Dask LocalCluster on 127.0.0.1, real MuJoCo.

Every check compares the stored rows with an uninterrupted serial run of the same
campaign: each unit present exactly once, and equal (bit for bit, as JSON).
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from test_campaign import quiet_run, rows_by_unit, tiny_campaign

from ftc.campaign.executors import BatchResult
from ftc.campaign.store import RESULTS
from ftc.config.campaign import load_campaign

#: 12 samples x 2 gains sets in batches of 2: 12 batches, so a kill lands mid-way.
SAMPLES, BATCH = 12, 2


@pytest.fixture(scope="module")
def reference(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, dict[int, dict]]:
    d = tmp_path_factory.mktemp("rel")
    camp = load_campaign(tiny_campaign(d, samples=SAMPLES, batch_size=BATCH))
    quiet_run(camp, d / "ref", workers=1)
    return d / "tiny.toml", rows_by_unit(d / "ref")


def _lines(path: Path) -> int:
    try:
        return path.read_bytes().count(b"\n")
    except FileNotFoundError:
        return 0


def test_sigkill_mid_campaign_then_resume(tmp_path: Path, reference) -> None:
    path, rows = reference
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "ftc.cli", "campaign", str(path), "--out", str(out),
           "--workers", "2", "--no-recordings", "--no-plots"]  # fmt: skip
    # its own session: the kill takes the forkserver and pool workers with it
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                         start_new_session=True)  # fmt: skip
    deadline = time.monotonic() + 60
    while _lines(out / RESULTS) < 1 and p.poll() is None and time.monotonic() < deadline:
        time.sleep(0.005)
    os.killpg(p.pid, signal.SIGKILL)
    p.wait()
    assert p.returncode == -signal.SIGKILL, p.stderr.read().decode()
    before = _lines(out / RESULTS)
    assert 0 < before < len(rows), "the kill should land mid-campaign"

    r = subprocess.run([*cmd, "--resume"], capture_output=True, text=True, timeout=120)
    assert r.returncode in (0, 1), r.stderr
    assert "resuming" in r.stdout
    assert rows_by_unit(out) == rows  # every unit exactly once, equal to the reference
    assert (out / "summary.json").is_file()


def test_dead_local_worker_process_is_replaced(tmp_path: Path, reference) -> None:
    path, rows = reference
    camp = load_campaign(path)
    killed: list[int] = []

    def kill_once(res: BatchResult) -> None:
        if not killed:  # the worker that sent this result is already on its next batch
            killed.append(res.pid)
            os.kill(res.pid, signal.SIGKILL)

    from ftc.campaign.executors import ProcessExecutor

    ex = ProcessExecutor(2)
    quiet_run(camp, tmp_path / "out", executor=ex, on_batch=kill_once)
    assert killed and ex.restarts >= 1
    assert rows_by_unit(tmp_path / "out") == rows


# --------------------------------------------------------------------------------------
# Dask
# --------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def cluster():
    distributed = pytest.importorskip("distributed")
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
        dashboard_address=None, worker_dashboard_address=None,
    ) as c:  # fmt: skip
        yield c


def test_dask_results_equal_the_local_run(tmp_path: Path, reference, cluster) -> None:
    path, rows = reference
    camp = load_campaign(path)
    quiet_run(camp, tmp_path / "out", scheduler=cluster.scheduler_address)
    assert rows_by_unit(tmp_path / "out") == rows


def test_dask_worker_killed_mid_campaign(tmp_path: Path, reference, cluster) -> None:
    from distributed import Client

    path, rows = reference
    camp = load_campaign(path)
    killed: list[tuple[str, list[str]]] = []
    with Client(cluster.scheduler_address) as c:
        before = set(c.scheduler_info()["workers"])

        def kill_busy_worker(res: BatchResult) -> None:
            if killed:
                return
            busy = {w: keys for w, keys in c.processing().items() if keys}
            if busy:
                w, keys = next(iter(busy.items()))
                pid = c.run(os.getpid, workers=[w])[w]
                killed.append((w, list(keys)))
                os.kill(pid, signal.SIGKILL)  # the worker process, mid-task

        quiet_run(camp, tmp_path / "out", scheduler=cluster.scheduler_address,
                  on_batch=kill_busy_worker)  # fmt: skip
        c.wait_for_workers(2, timeout=60)
        after = set(c.scheduler_info()["workers"])
    assert killed, "no worker was busy when the first batch finished"
    worker, keys = killed[0]
    assert worker in before and worker not in after  # the nanny started a new process
    assert rows_by_unit(tmp_path / "out") == rows  # its batches ran again: nothing lost
