"""Load test of the REST API: many concurrent clients asking for routes, next to one client alone.

Starts ``ctmap serve`` on 127.0.0.1 (a free port) over a twin, then in the same run:

1. one client sends ``--single`` route requests one after another (its throughput is the peer);
2. ``--clients`` concurrent clients, each on its own keep-alive connection, send ``--requests`` route
   requests in total;

the two phases alternate over ``--rounds`` rounds, so that load from other processes falls on both.

Route pairs are random cell centres of the twin's largest walkable area (4-connected, so every pair
has a route and a correct server answers all of them with 200). Prints the error count, throughput
(requests/s), p50 and p99 latency of both phases and the throughput ratio.

Goals (issue "REST API and the web map"): 0 errors, concurrent throughput >= 1.6x the single
client's, p99 < 1 s.

    .venv/bin/python benchmarks/load.py                 # synthetic 700 x 600 m twin (the paper's size)
    .venv/bin/python benchmarks/load.py --twin DIR      # any twin directory, e.g. the default twin
    .venv/bin/python benchmarks/load.py --mixed         # the soak: routes and compares beside live updates,
                                                        # 50 clients, 10 minutes, --workers 2 (benchmarks/soak.py)
"""

from __future__ import annotations

import argparse
import asyncio
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import numpy as np


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def route_pairs(twin, n: int, seed: int) -> list[tuple[list[float], list[float]]]:
    """``n`` random (start, end) pairs of cell centres (metres) in the largest 4-connected walkable area."""
    from ctmap.raster import largest_component

    cells = np.argwhere(largest_component(twin.walkable))  # (iy, ix)
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(cells), size=(n, 2))
    c = twin.cell_size
    pts = (cells[:, ::-1] + 0.5) * c
    return [(pts[a].tolist(), pts[b].tolist()) for a, b in idx]


def start_server(twin_dir: Path, port: int, workers: int, log, extra=()) -> subprocess.Popen:
    """``ctmap serve`` in its own process group, on 127.0.0.1 only; its stderr goes to ``log``.
    Run with the interpreter running this script (so ``PYTHONPATH`` picks the code under test)."""
    cmd = [sys.executable, "-c", "from ctmap.interfaces.cli import main; main()"]
    cmd += ["serve", str(twin_dir), "--host", "127.0.0.1", "--port", str(port), "--workers", str(workers),
            "--rate-limit", "0", *map(str, extra)]  # the load comes from one address: no per-client limit
    return subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=log)


def wait_ready(url: str, proc: subprocess.Popen, workers: int, timeout_s: float = 180.0) -> set[int]:
    """Wait until /api/health answers from every worker process (bounded); returns their pids."""
    t0 = time.time()
    pids: set[int] = set()
    while time.time() - t0 < timeout_s:
        if proc.poll() is not None:
            raise RuntimeError("server exited early (its log follows)")
        try:
            pids.add(httpx.get(url + "/api/health", timeout=5).json()["pid"])
            if len(pids) >= workers:
                return pids
        except httpx.HTTPError:
            time.sleep(0.2)
    if pids:
        return pids  # some workers answered
    raise RuntimeError("server did not become ready")


def cpu_seconds(pids) -> float:
    """User + system CPU seconds used so far by processes ``pids`` (Linux /proc)."""
    tick = os.sysconf("SC_CLK_TCK")
    total = 0.0
    for pid in pids:
        try:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / tick
        except (OSError, ValueError, IndexError):
            pass
    return total


def stop_server(proc: subprocess.Popen) -> None:
    try:
        os.killpg(proc.pid, signal.SIGTERM)
        proc.wait(timeout=30)
    except (ProcessLookupError, subprocess.TimeoutExpired):
        try:
            os.killpg(proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass


class RawConnection:
    """One keep-alive HTTP/1.1 connection (asyncio streams): a lean load generator, so that on a small
    machine the client takes little of the CPU the server needs. Reads Content-Length bodies."""

    def __init__(self, host: str, port: int):
        self.host, self.port = host, port
        self.reader = self.writer = None

    async def post(self, path: str, body: bytes) -> tuple[int, str, bytes]:
        status, headers, data = await self.request("POST", path, body)
        return status, headers.get("x-ctmap-worker", "?"), data

    async def request(self, method: str, path: str, body: bytes = b"", headers: dict | None = None):
        """``(status, headers, body)``; header names lower-case."""
        if self.writer is None:
            self.reader, self.writer = await asyncio.open_connection(self.host, self.port)
        extra = "".join(f"{k}: {v}\r\n" for k, v in (headers or {}).items()).encode()
        ctype = b"Content-Type: application/json\r\n" if method == "POST" else b""
        self.writer.write(b"%s %s HTTP/1.1\r\nHost: %s\r\n%s%sContent-Length: %d\r\n\r\n%s" % (
            method.encode(), path.encode(), self.host.encode(), ctype, extra, len(body), body))
        status_line = await self.reader.readline()
        if not status_line:
            await self.close()
            raise ConnectionError("connection closed by the server")
        status, length, got = int(status_line.split()[1]), 0, {}
        while (line := await self.reader.readline()) not in (b"\r\n", b""):
            key, _, val = line.partition(b":")
            got[key.strip().lower().decode()] = val.strip().decode()
        length = int(got.get("content-length", 0))
        return status, got, await self.reader.readexactly(length)

    async def close(self):
        if self.writer is not None:
            self.writer.close()
            self.reader = self.writer = None


class HttpxConnection:
    """The same interface over an httpx.AsyncClient (``--client httpx``), for comparison."""

    def __init__(self, url: str):
        self.client = httpx.AsyncClient(base_url=url, timeout=60.0)

    async def post(self, path: str, body: bytes) -> tuple[int, str, bytes]:
        r = await self.client.post(path, content=body, headers={"content-type": "application/json"})
        return r.status_code, r.headers.get("x-ctmap-worker", "?"), r.content

    async def close(self):
        await self.client.aclose()


async def run_phase(url: str, pairs, clients: int, objective: str, server_pids=(), kind: str = "raw") -> dict:
    """Send every pair once from ``clients`` concurrent clients, each with its own keep-alive
    connection; latency per request in seconds, a request counts as an error unless it is a 200
    GeoJSON Feature."""
    import json
    from urllib.parse import urlsplit

    u = urlsplit(url)
    queue: asyncio.Queue = asyncio.Queue()
    for s, d in pairs:
        queue.put_nowait(json.dumps({"start": s, "end": d, "objective": objective}).encode())
    lat: list[float] = []
    errors: dict[str, int] = {}
    per_worker: dict[str, int] = {}

    async def client():
        conn = RawConnection(u.hostname, u.port) if kind == "raw" else HttpxConnection(url)
        try:
            while True:
                try:
                    body = queue.get_nowait()
                except asyncio.QueueEmpty:
                    return
                t = time.perf_counter()
                try:
                    status, worker, data = await conn.post("/api/route", body)
                    ok = status == 200 and data.startswith(b'{"type":"Feature"')
                    key = None if ok else f"HTTP {status} {data[:80]!r}"
                    per_worker[worker] = per_worker.get(worker, 0) + 1
                except (OSError, asyncio.IncompleteReadError, httpx.HTTPError) as e:
                    key = type(e).__name__
                    await conn.close()
                lat.append(time.perf_counter() - t)
                if key:
                    errors[key] = errors.get(key, 0) + 1
        finally:
            await conn.close()

    t0, c0, s0 = time.perf_counter(), time.process_time(), cpu_seconds(server_pids)
    await asyncio.gather(*(client() for _ in range(clients)))
    wall, cpu = time.perf_counter() - t0, time.process_time() - c0
    server_cpu = cpu_seconds(server_pids) - s0
    return {"lat": lat, "errors": errors, "per_worker": per_worker, "wall_s": wall, "client_cpu_s": cpu,
            "server_cpu_s": server_cpu}


def summarize(runs: list[dict]) -> dict:
    """One phase's figures over its rounds: throughput = requests / wall time, latency percentiles
    over every request, CPU per request of the server processes and of this client."""
    lat = np.concatenate([r["lat"] for r in runs])
    n, wall = len(lat), sum(r["wall_s"] for r in runs)
    errors: dict[str, int] = {}
    per_worker: dict[str, int] = {}
    for r in runs:
        for k, v in r["errors"].items():
            errors[k] = errors.get(k, 0) + v
        for k, v in r["per_worker"].items():
            per_worker[k] = per_worker.get(k, 0) + v
    return {"requests": n, "errors": sum(errors.values()), "error_kinds": errors, "throughput": n / wall,
            "p50_ms": 1e3 * np.percentile(lat, 50), "p99_ms": 1e3 * np.percentile(lat, 99),
            "per_worker": sorted(per_worker.values(), reverse=True),
            "server_cpu_ms": 1e3 * sum(r["server_cpu_s"] for r in runs) / n,
            "client_cpu_ms": 1e3 * sum(r["client_cpu_s"] for r in runs) / n}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--twin", type=Path, help="twin directory (default: a synthetic 700 x 600 m twin, 4 BS)")
    ap.add_argument("--clients", type=int, default=50)
    ap.add_argument("--requests", type=int, default=2000)
    ap.add_argument("--single", type=int, default=300, help="requests of the single-client phase")
    ap.add_argument("--workers", type=int, default=2, help="server processes (ctmap serve --workers)")
    ap.add_argument("--objective", default="inverse-signal")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--rounds", type=int, default=4,
                    help="the two phases alternate this many times (each with its share of the requests), so "
                    "that other load on the machine falls on both alike")
    ap.add_argument("--client", choices=("raw", "httpx"), default="raw",
                    help="load generator: lean asyncio HTTP/1.1 (default) or httpx.AsyncClient")
    ap.add_argument("--mixed", action="store_true",
                    help="soak instead: --clients routing and comparing for --duration seconds while one client "
                    "posts an update every --update-every seconds (benchmarks/soak.py)")
    ap.add_argument("--duration", type=float, default=600.0, help="--mixed: seconds of load")
    ap.add_argument("--update-every", type=float, default=3.0, help="--mixed: seconds between updates")
    ap.add_argument("--compare-share", type=float, default=0.3, help="--mixed: share of compare requests")
    args = ap.parse_args(argv)
    if args.mixed:
        from soak import run_soak  # benchmarks/soak.py, beside this file

        return run_soak(args, free_port=free_port, route_pairs=route_pairs, start_server=start_server,
                        wait_ready=wait_ready, stop_server=stop_server, connection=RawConnection)

    from ctmap.twin.model import Twin

    tmp = None
    if args.twin is None:
        from ctmap.twin.synthetic import synthetic_twin

        tmp = Path(tempfile.mkdtemp(prefix="ctmap-load-"))
        twin_dir = tmp / "twin"
        twin = synthetic_twin(nx=700, ny=600, n_buildings=60, n_bs=4, seed=1)
        twin.save(twin_dir)
        label = "synthetic 700 x 600 cells, 4 BS (test stand-in)"
    else:
        twin_dir = args.twin
        twin = Twin.load(twin_dir)
        label = str(twin_dir)
    pairs = route_pairs(twin, args.requests + args.single + 20, args.seed)
    warm, single, many = pairs[:20], pairs[20:20 + args.single], pairs[20 + args.single:]

    port = free_port()
    url = f"http://127.0.0.1:{port}"
    print(f"twin: {label}; {twin.nx} x {twin.ny} cells; objective {args.objective}; "
          f"server: ctmap serve --workers {args.workers} on {url}; client: {args.client}; {os.cpu_count()} CPUs; "
          f"load average before: {os.getloadavg()[0]:.2f}", flush=True)
    log = tempfile.TemporaryFile()
    proc = start_server(twin_dir, port, args.workers, log)
    try:
        t0 = time.time()
        pids = wait_ready(url, proc, args.workers)
        print(f"server ready in {time.time() - t0:.1f} s", flush=True)
        asyncio.run(run_phase(url, warm, min(args.workers * 2, len(warm)), args.objective, kind=args.client))
        ones, concs = [], []
        for k in range(args.rounds):
            ones.append(asyncio.run(run_phase(url, single[k::args.rounds], 1, args.objective, pids, args.client)))
            concs.append(asyncio.run(run_phase(url, many[k::args.rounds], args.clients, args.objective, pids,
                                               args.client)))
        one, conc = summarize(ones), summarize(concs)
    except BaseException:
        stop_server(proc)
        log.seek(0)
        sys.stderr.write(log.read().decode(errors="replace")[-3000:])
        raise
    finally:
        stop_server(proc)
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)

    print(f"\n{'phase':<14}{'requests':>9}{'errors':>8}{'req/s':>9}{'p50 ms':>9}{'p99 ms':>9}"
          f"{'CPU ms/req: server':>20}{'client':>8}{'server cores busy':>19}")
    for name, r in (("1 client", one), (f"{args.clients} clients", conc)):
        print(f"{name:<14}{r['requests']:>9}{r['errors']:>8}{r['throughput']:>9.1f}{r['p50_ms']:>9.1f}"
              f"{r['p99_ms']:>9.1f}{r['server_cpu_ms']:>20.2f}{r['client_cpu_ms']:>8.2f}"
              f"{r['throughput'] * r['server_cpu_ms'] / 1e3:>19.2f}")
    print(f"requests answered per server process ({args.clients} clients): {conc['per_worker']}")
    ratio = conc["throughput"] / one["throughput"]
    print(f"\nthroughput ratio ({args.clients} clients / 1 client): {ratio:.2f}x  (goal >= 1.6x)")
    print(f"errors: {conc['errors'] + one['errors']}  (goal 0){'  ' + str(conc['error_kinds']) if conc['errors'] else ''}")
    print(f"p99 with {args.clients} clients: {conc['p99_ms']:.0f} ms  (goal < 1000 ms)")
    print(f"load average after: {os.getloadavg()[0]:.2f} (other processes on this machine share its CPUs)")
    log.seek(0)
    server_log = log.read().decode(errors="replace").strip()
    if server_log:
        print("\nserver log (tail):\n" + server_log[-2000:])
    return 0


if __name__ == "__main__":
    sys.exit(main())
