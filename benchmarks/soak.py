"""The soak of ``benchmarks/load.py --mixed``: many clients routing and comparing while one client
posts a live update every few seconds, against ``ctmap serve --workers N`` with a write token.

The server runs over a copy of the twin (updates are saved into its directory, the version log the
workers follow). Clients: ``--clients`` keep-alive connections sending ``/api/route`` (a random
objective), ``/api/compare`` (``--compare-share`` of requests) and ``/api/twin`` (one in ten: the
whole state, to check it is one version's). The updater: a ``set_power`` every ``--update-every``
seconds, each followed by polling ``/api/health`` on new connections until every worker serves it.

Reported: requests served, 5xx count, other non-200 by code, p50/p99 latency per kind, updates
applied and seen by every worker (with the delay), lost updates (applied but missing from the final
log or never served by a worker), torn answers (a body's version differing from its
X-CTMap-Twin-Version header, or a state that is not that version's), and the server's memory (sum of
the worker processes' RSS) right after start-up, after the warm-up (the first tenth of the run) and
at the end. Goals (issue 22): 0 5xx, 0 lost or torn, memory growth <= 5 % after warm-up.
"""

from __future__ import annotations

import asyncio
import json
import os
import random
import re
import shutil
import tempfile
import time
from pathlib import Path

import numpy as np

TOKEN = "soak-benchmark-token-" + os.urandom(8).hex()
VERSION_RE = re.compile(rb'"twin_version":(\d+)')


def rss_mb(pids) -> float:
    total = 0
    for pid in pids:
        try:
            for line in Path(f"/proc/{pid}/status").read_text().splitlines():
                if line.startswith("VmRSS:"):
                    total += int(line.split()[1])
        except OSError:
            pass
    return total / 1024


def children(pid: int) -> list[int]:
    out = []
    for p in Path("/proc").iterdir():
        if p.name.isdigit():
            try:
                if int((p / "stat").read_text().rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(p.name))
            except (OSError, ValueError, IndexError):
                pass
    return out


def run_soak(args, *, free_port, route_pairs, start_server, wait_ready, stop_server, connection) -> int:
    from ctmap.twin.live import LiveTwin
    from ctmap.twin.model import Twin

    tmp = Path(tempfile.mkdtemp(prefix="ctmap-soak-"))
    twin_dir = tmp / "twin"
    if args.twin is None:
        from ctmap.twin.synthetic import synthetic_twin

        synthetic_twin(nx=700, ny=600, n_buildings=60, n_bs=4, seed=1).save(twin_dir)
        label = "synthetic 700 x 600 cells, 4 BS (test stand-in)"
    else:
        shutil.copytree(args.twin, twin_dir)
        label = f"copy of {args.twin}"
    twin = Twin.load(twin_dir)
    (tmp / "tokens").write_text(TOKEN + "\n")
    pairs = route_pairs(twin, 5000, args.seed)
    bs = twin.base_stations[0]
    power = {twin.version: bs.power_dbm}  # version -> BS power in it
    port = free_port()
    url = f"http://127.0.0.1:{port}"
    print(f"soak: twin {label}; {twin.nx} x {twin.ny} cells; ctmap serve --workers {args.workers} --token-file ... "
          f"on {url}; {args.clients} clients for {args.duration:.0f} s, an update every {args.update_every:g} s; "
          f"{os.cpu_count()} CPUs; load average before: {os.getloadavg()[0]:.2f}", flush=True)
    log = tempfile.TemporaryFile()
    proc = start_server(twin_dir, port, args.workers, log, extra=["--token-file", tmp / "tokens"])
    try:
        pids = wait_ready(url, proc, args.workers)
        server_pids = [proc.pid, *children(proc.pid)]
        mem0 = rss_mb(server_pids)
        res = asyncio.run(_soak(args, url, pairs, bs.name, power, pids, connection,
                                lambda: rss_mb(server_pids)))
        mem_end = rss_mb(server_pids)
        log_versions = [r["version"] for r in LiveTwin(twin_dir).versions()]
        final = Twin.load(twin_dir)
    except BaseException:
        stop_server(proc)
        log.seek(0)
        print(log.read().decode(errors="replace")[-3000:])
        raise
    finally:
        stop_server(proc)
    applied = res["applied"]
    # lost: acknowledged but not in the final log, or not served (itself or a later version) by a worker
    lost = [v for v in applied if v not in log_versions]
    torn = res["torn"]
    lat = res["lat"]
    print(f"\nrequests served: {res['n']} in {res['wall_s']:.0f} s ({res['n'] / res['wall_s']:.1f} req/s)")
    print(f"5xx: {res['status'].get('5xx', 0)}; by status: {dict(sorted(res['status'].items()))}; "
          f"errors by code: {res['codes'] or 'none'}; connection errors: {res['conn_errors']}")
    for kind in sorted(lat):
        a = np.asarray(lat[kind]) * 1e3
        print(f"  {kind:<8} {len(a):>7} requests  p50 {np.percentile(a, 50):8.1f} ms  p99 {np.percentile(a, 99):8.1f} ms")
    allv = np.concatenate([np.asarray(v) for v in lat.values()]) * 1e3
    print(f"  {'all':<8} {len(allv):>7} requests  p50 {np.percentile(allv, 50):8.1f} ms  p99 {np.percentile(allv, 99):8.1f} ms")
    d = np.asarray(res["delays"]) if res["delays"] else np.zeros(1)
    print(f"updates applied: {len(applied)} (versions {applied[0] if applied else '-'}..{applied[-1] if applied else '-'}), "
          f"through workers {res['writers']}; served by all {len(pids)} workers: {len(res['seen_by_all'])}, "
          f"by a later version only (a worker skipped it): {res['skipped']}; delay from the writer serving it to "
          f"the last worker serving it (server clocks): median {np.median(d):.2f} s, p99 {np.percentile(d, 99):.2f} s, "
          f"max {d.max():.2f} s")
    print(f"final log: versions 1..{max(log_versions)} contiguous: {log_versions == list(range(1, max(log_versions) + 1))}; "
          f"final BS power {final.base_stations[0].power_dbm} == last set {power[max(power)]}: "
          f"{final.base_stations[0].power_dbm == power[max(power)]}")
    print(f"lost updates: {len(lost)}; torn answers: {len(torn)}{' ' + str(torn[:5]) if torn else ''}")
    warm = res["mem_warm"]
    print(f"server memory (RSS of {len(server_pids)} processes): start {mem0:.0f} MB, after warm-up {warm:.0f} MB, "
          f"end {mem_end:.0f} MB; growth after warm-up {100 * (mem_end - warm) / warm:+.1f} % (goal <= 5 %), "
          f"from start {100 * (mem_end - mem0) / mem0:+.1f} %")
    print(f"load average after: {os.getloadavg()[0]:.2f} (other processes on this machine share its CPUs)")
    shutil.rmtree(tmp, ignore_errors=True)
    return 0


async def _soak(args, url, pairs, bs_name, power, pids, connection, memory) -> dict:
    from urllib.parse import urlsplit

    u = urlsplit(url)
    host, port = u.hostname, u.port
    t_end = time.perf_counter() + args.duration
    warm_at = time.perf_counter() + args.duration / 10
    out = {"n": 0, "status": {}, "codes": {}, "conn_errors": 0, "lat": {}, "torn": [], "applied": [],
           "seen_by_all": set(), "delays": [], "writer_of": {}, "skipped": 0, "mem_warm": None}
    objectives = ["shortest", "inverse-signal", "balanced", "widest", "coverage"]
    rng = random.Random(args.seed)

    def record(kind, status, headers, body, dt):
        out["n"] += 1
        key = "5xx" if status >= 500 else str(status)
        out["status"][key] = out["status"].get(key, 0) + 1
        out["lat"].setdefault(kind, []).append(dt)
        if status != 200:
            try:
                code = json.loads(body).get("code", "?")
            except ValueError:
                code = "?"
            out["codes"][code] = out["codes"].get(code, 0) + 1
            return
        hv = int(headers.get("x-ctmap-twin-version", -1))
        if kind == "twin":
            info = json.loads(body)
            if info["version"] != hv or (hv in power and info["base_stations"][0]["power_dbm"] != power[hv]):
                out["torn"].append((kind, hv, info["version"], info["base_stations"][0]["power_dbm"]))
        else:
            vs = {int(v) for v in VERSION_RE.findall(body)}
            if vs != {hv}:
                out["torn"].append((kind, hv, sorted(vs)))

    async def client(i):
        conn = connection(host, port)
        r = random.Random(args.seed * 1000 + i)
        while time.perf_counter() < t_end:
            s, d = pairs[r.randrange(len(pairs))]
            x = r.random()
            if x < 0.1:
                kind, method, path, body = "twin", "GET", "/api/twin", b""
            elif x < 0.1 + args.compare_share:
                kind, method, path = "compare", "POST", "/api/compare"
                body = json.dumps({"start": s, "end": d}).encode()
            else:
                kind, method, path = "route", "POST", "/api/route"
                body = json.dumps({"start": s, "end": d, "objective": r.choice(objectives)}).encode()
            t = time.perf_counter()
            try:
                status, headers, data = await conn.request(method, path, body)
            except (OSError, asyncio.IncompleteReadError) as e:  # noqa: F841
                out["conn_errors"] += 1
                await conn.close()
                continue
            record(kind, status, headers, data, time.perf_counter() - t)
        await conn.close()

    async def updater():
        k = 0
        base = power[max(power)]
        while time.perf_counter() + args.update_every < t_end:
            t_next = time.perf_counter() + args.update_every
            k += 1
            p = base - (k % 7)  # a different power from the version before, every time
            body = json.dumps({"events": [{"type": "set_power", "bs": bs_name, "power_dbm": p}]}).encode()
            conn = connection(host, port)  # a new connection per update: an idle one may have been closed
            try:
                status, headers, data = await conn.request("POST", "/api/twin/events", body,
                                                           {"Authorization": f"Bearer {TOKEN}"})
            except (OSError, asyncio.IncompleteReadError):
                out["codes"]["update connection error"] = out["codes"].get("update connection error", 0) + 1
                continue
            finally:
                await conn.close()
            if status != 200:
                out["codes"]["update " + str(status)] = out["codes"].get("update " + str(status), 0) + 1
            else:
                v = json.loads(data)["twin_version"]
                power[v] = p
                out["applied"].append(v)
                out["writer_of"][v] = headers.get("x-ctmap-worker")
            await asyncio.sleep(max(0.0, t_next - time.perf_counter()))

    async def served_times():
        """Every worker's ``version_times`` (when it began serving each version), once the load stopped."""
        got: dict[str, dict] = {}
        while len(got) < len(pids):
            c = connection(host, port)  # a new connection: the kernel picks the worker
            try:
                status, headers, data = await c.request("GET", "/api/health")
            finally:
                await c.close()
            if status == 200:
                h = json.loads(data)
                if h["twin_version"] >= max(out["applied"] or [1]):
                    got[headers.get("x-ctmap-worker")] = {int(v): t for v, t in h["version_times"].items()}
            await asyncio.sleep(0.1)
        return got

    async def memory_probe():
        await asyncio.sleep(max(0.0, warm_at - time.perf_counter()))
        out["mem_warm"] = memory()

    t0 = time.perf_counter()
    await asyncio.gather(*(client(i) for i in range(args.clients)), updater(), memory_probe())
    out["wall_s"] = time.perf_counter() - t0
    times = await served_times()
    out["writers"] = sorted({w for w in out["writer_of"].values() if w})
    for v in out["applied"]:
        w = out["writer_of"][v]
        if all(v in t for t in times.values()):
            out["seen_by_all"].add(v)
            out["delays"].append(max(t[v] for t in times.values()) - times[w][v])
        else:  # a worker went from an earlier version straight to a later one (which includes this one)
            out["skipped"] += 1
    return out
