"""`ctmap serve` as a user runs it: a real uvicorn server on 127.0.0.1, one worker and two workers."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import httpx
import numpy as np
import pytest

CTMAP = [str(Path(sys.executable).with_name("ctmap"))]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def twin_dir(synthetic, tmp_path_factory):
    d = tmp_path_factory.mktemp("serve") / "twin"
    synthetic.copy().save(d)
    return d


def start(args, port):
    proc = subprocess.Popen(CTMAP + ["serve", *map(str, args), "--port", str(port)], start_new_session=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    url = f"http://127.0.0.1:{port}"
    for _ in range(600):  # bounded wait for start-up (imports, twin, preprocessing)
        if proc.poll() is not None:
            raise AssertionError(proc.stderr.read().decode())
        try:
            if httpx.get(url + "/api/health", timeout=2).status_code == 200:
                return proc, url
        except httpx.HTTPError:
            time.sleep(0.1)
    stop(proc)
    raise AssertionError("server did not start")


def stop(proc):
    os.killpg(proc.pid, signal.SIGTERM)
    try:
        proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()


def pair(twin):
    cells = np.argwhere(twin.walkable)
    s, d = cells[0], cells[-1]
    c = twin.cell_size
    return [(s[1] + 0.5) * c, (s[0] + 0.5) * c], [(d[1] + 0.5) * c, (d[0] + 0.5) * c]


def test_serve_one_worker(twin_dir, synthetic):
    proc, url = start([twin_dir], free_port())
    try:
        s, d = pair(synthetic)
        r = httpx.post(url + "/api/route", json={"start": s, "end": d, "objective": "shortest"})
        assert r.status_code == 200 and r.json()["properties"]["objective"] == "shortest"
        assert httpx.get(url + "/").status_code == 200
        assert "paths" in httpx.get(url + "/openapi.json").json()
        assert httpx.get(url + "/api/health").json()["live_updates"] is True
        cli = subprocess.run(CTMAP + ["twin", "info", str(twin_dir), "--json"], capture_output=True, text=True)
        assert cli.returncode == 0, cli.stderr
        assert httpx.get(url + "/api/twin").json() == json.loads(cli.stdout)  # the same facts as the CLI
    finally:
        stop(proc)
    assert proc.returncode in (0, -signal.SIGTERM)  # a clean shutdown (uvicorn re-raises the signal)
    assert b"Traceback" not in proc.stderr.read()


TOKEN = "two-workers-test-token-0123456789"


def worker_answer(url, path, want_pid=None, **kw):
    """GET ``path`` on a new connection (the kernel picks the worker) until ``want_pid`` answers."""
    for _ in range(2000):
        r = httpx.get(url + path, **kw)
        if want_pid is None or r.headers["x-ctmap-worker"] == want_pid:
            return r
    raise AssertionError(f"worker {want_pid} never answered")


def test_serve_two_workers_share_live_updates(synthetic, tmp_path):
    """Two real worker processes: an update posted through one is served by both within the
    documented delay, answers never mix versions, and writes through either worker make one linear log."""
    import threading

    from ctmap.interfaces.api.follow import FOLLOW_DELAY_S
    from ctmap.twin.live import LiveTwin
    from ctmap.twin.model import Twin

    d = tmp_path / "twin"
    synthetic.copy().save(d)
    (tmp_path / "tokens").write_text(TOKEN + "\n")
    proc, url = start([d, "--workers", "2", "--token-file", tmp_path / "tokens", "--rate-limit", "0"], free_port())
    bs = synthetic.base_stations[0]
    power = {1: bs.power_dbm}  # version -> BS1 power in that version
    try:
        pids = set()
        for _ in range(1200):  # new connections are spread over both processes by the kernel, once
            pids.add(httpx.get(url + "/api/health").json()["pid"])  # the second one has started too
            if len(pids) == 2:
                break
            time.sleep(0.05)
        assert len(pids) == 2
        auth = {"Authorization": f"Bearer {TOKEN}"}
        ev = {"events": [{"type": "disable_bs", "bs": "BS1"}]}
        assert httpx.post(url + "/api/twin/events", json=ev).status_code == 401  # no token: refused by any worker
        mixed, seen, done = [], [], threading.Event()

        def reader():  # every answer: header version == body version, and the body is that version's
            while not done.is_set():
                r = httpx.get(url + "/api/twin")
                v = int(r.headers["x-ctmap-twin-version"])
                body = r.json()
                seen.append((r.headers["x-ctmap-worker"], v))
                if body["version"] != v or (v in power and body["base_stations"][0]["power_dbm"] != power[v]):
                    mixed.append((v, body["version"], body["base_stations"][0]["power_dbm"]))

        readers = [threading.Thread(target=reader) for _ in range(3)]
        for th in readers:
            th.start()
        writers = set()
        for k in range(1, 5):  # four updates, each through whichever worker the kernel picks
            power[k + 1] = bs.power_dbm - 3 * k
            r = httpx.post(url + "/api/twin/events", headers=auth,
                           json={"events": [{"type": "set_power", "bs": bs.name, "power_dbm": power[k + 1]}]})
            assert r.status_code == 200, r.text
            assert r.json()["twin_version"] == k + 1 == int(r.headers["x-ctmap-twin-version"])
            writers.add(r.headers["x-ctmap-worker"])
            time.sleep(FOLLOW_DELAY_S)  # the documented delay: now every worker serves it
            for pid in pids:
                h = worker_answer(url, "/api/health", str(pid)).json()
                assert h["twin_version"] == k + 1 and h["shared_log"] is True, (pid, h)
        done.set()
        for th in readers:
            th.join()
        assert not mixed, mixed[:5]
        assert {p for p, _ in seen} == {str(p) for p in pids} and {v for _, v in seen} >= {1, 5}
        log = worker_answer(url, "/api/twin/versions").json()["versions"]
        assert [row["version"] for row in log] == [1, 2, 3, 4, 5]
    finally:
        stop(proc)
    on_disk = Twin.load(d)
    assert on_disk.version == 5 and on_disk.base_stations[0].power_dbm == power[5]
    assert [row["version"] for row in LiveTwin(d).versions()] == [1, 2, 3, 4, 5]


def test_serve_bad_input_is_one_line(tmp_path):
    r = subprocess.run(CTMAP + ["serve", str(tmp_path / "nothing")], capture_output=True, text=True)
    assert r.returncode == 2
    assert r.stderr.strip().splitlines()[-1].startswith("InvalidTwin:")
    assert "Traceback" not in r.stderr
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        r = subprocess.run(CTMAP + ["serve", str(tmp_path / "nothing"), "--port", str(port)], capture_output=True, text=True)
        assert r.returncode == 2 and "Traceback" not in r.stderr


def test_serve_port_zero_announces_the_port(twin_dir):
    import re

    proc = subprocess.Popen(CTMAP + ["serve", str(twin_dir), "--port", "0"], start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    try:
        line = proc.stderr.readline()  # announced once the socket is bound and the twin prepared
        m = re.search(r"http://127\.0\.0\.1:(\d+)/", line)
        assert m and int(m.group(1)) > 0, line
        for _ in range(600):
            try:
                assert httpx.get(f"http://127.0.0.1:{m.group(1)}/api/health", timeout=2).status_code == 200
                break
            except httpx.HTTPError:
                time.sleep(0.05)
    finally:
        stop(proc)
