"""The build's ray tracing on Dask (ctmap.twin.distbuild): a real ``dask scheduler`` and two ``dask worker``
processes on 127.0.0.1 give the serial build's arrays bit for bit, also when one worker is killed mid-build;
a build whose client is killed with SIGKILL reuses the finished tasks when started again."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from ctmap.twin.build import build_twin
from ctmap.twin.model import Twin
from ctmap.twin.radio import RTSettings

from conftest import SMALL_TWIN_KW

pytestmark = pytest.mark.raytrace
BIN = Path(sys.executable).parent
SETTINGS = dict(samples_per_tx=1_000_000, max_depth=4, convergence_bs=-1)


def wait_for(cond, what, timeout=300):
    t0 = time.time()
    while not cond():
        if time.time() - t0 > timeout:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.2)


@pytest.fixture()
def cluster(tmp_path):
    """``dask scheduler`` and two ``dask worker --no-nanny`` processes (so a worker's pid is the worker)."""
    sched_file = tmp_path / "scheduler.json"
    procs = {"scheduler": subprocess.Popen([str(BIN / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
                                            "--no-dashboard", "--scheduler-file", str(sched_file)],
                                           cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)}
    try:
        wait_for(lambda: sched_file.exists() and sched_file.stat().st_size > 0, "the scheduler")
        address = json.loads(sched_file.read_text())["address"]
        for k in range(2):
            procs[f"w{k}"] = subprocess.Popen([str(BIN / "dask"), "worker", address, "--nthreads", "1", "--no-nanny",
                                               "--no-dashboard", "--local-directory", str(tmp_path)],
                                              cwd=tmp_path, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        from distributed import Client

        with Client(address, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
        yield address, procs
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.terminate()
        for p in procs.values():
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_two_real_workers_give_the_serial_arrays_even_when_one_is_killed(cluster, small_twin_dir, tmp_path):
    from distributed import Client

    address, procs = cluster
    out = tmp_path / "twin"
    lines = []
    done = {}

    def kill_a_worker_once_both_trace():
        with Client(address) as c:
            wait_for(lambda: sum(len(v) for v in c.processing().values()) >= 2, "two running tasks")
        os.kill(procs["w1"].pid, signal.SIGKILL)
        done["killed"] = True

    import threading

    killer = threading.Thread(target=kill_a_worker_once_both_trace, daemon=True)
    killer.start()
    build_twin(out, settings=RTSettings(**SETTINGS), per_bs_figures=False, figures=False, scheduler=address,
               progress=lines.append, **SMALL_TWIN_KW)
    killer.join(timeout=60)
    assert done.get("killed") and procs["w1"].poll() is not None  # the build finished without that worker
    serial, dist = Twin.load(small_twin_dir), Twin.load(out)
    assert np.array_equal(serial.path_gain, dist.path_gain)  # bit for bit: same seeds, one Dr.Jit thread each
    assert np.array_equal(serial.walkable, dist.walkable)
    assert dist.manifest["timings_s"]["dask"]["tasks"] == 2
    assert any(line.startswith("ray tracing on Dask: 2 tasks") for line in lines)
    assert not (tmp_path / ".twin.build").exists()  # the work directory goes once the twin is saved


def test_a_killed_client_is_resumed_with_the_finished_tasks(small_twin_dir, tmp_path):
    out = tmp_path / "twin"
    w, h = SMALL_TWIN_KW["size_m"]
    cmd = [str(BIN / "ctmap"), "twin", "build", "--out", str(out), "--size", f"{w:g}x{h:g}", "--n-bs",
           str(SMALL_TWIN_KW["n_bs"]), "--rays", "1e6", "--max-depth", "4", "--convergence-factor", "0",
           "--workers", "1"]
    tasks = tmp_path / ".twin.build" / "tasks"
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
    try:
        wait_for(lambda: len(list(tasks.glob("bs*.npy"))) >= 1, "the first finished task", timeout=600)
    finally:
        os.killpg(p.pid, signal.SIGKILL)  # the client and its local workers, mid-build
        p.wait()
    assert not (out / "twin.json").exists()
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert res.returncode == 0, res.stderr[-2000:]
    reused = [line for line in res.stderr.splitlines() if line.startswith("ray tracing on Dask")]
    assert reused and " 0 reused" not in reused[0], res.stderr[-2000:]
    assert np.array_equal(Twin.load(out).path_gain, Twin.load(small_twin_dir).path_gain)


def test_an_unreachable_scheduler_leaves_nothing_behind(tmp_path, monkeypatch):
    from ctmap import cluster
    from ctmap.errors import ClusterUnavailable

    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 2)  # the same refusal, sooner

    out = tmp_path / "twin"
    with pytest.raises(ClusterUnavailable, match="tcp://127.0.0.1:9"):
        build_twin(out, settings=RTSettings(**SETTINGS), per_bs_figures=False, figures=False,
                   scheduler="tcp://127.0.0.1:9", **SMALL_TWIN_KW)
    assert not out.exists() and not (tmp_path / ".twin.build").exists()
