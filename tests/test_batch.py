"""``ctmap route-batch`` on Dask: real ``dask scheduler`` / ``dask worker`` processes on 127.0.0.1 and an
embedded LocalCluster; every row against ``Twin.route`` on the same pair; malformed files and an
unreachable scheduler refused before anything is written; GeoParquet with the local frame's CRS."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from pyproj import Transformer
from typer.testing import CliRunner

from ctmap.errors import ClusterUnavailable, CTMapError, InsideBuilding, InvalidInput
from ctmap.interfaces.cli import app
from ctmap.twin import batch
from ctmap.twin.model import Twin

DASK = str(Path(sys.executable).with_name("dask"))


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


@pytest.fixture(scope="module")
def twin_dir(tmp_path_factory, synthetic):
    d = tmp_path_factory.mktemp("batch") / "twin"
    t = synthetic.copy()
    walk = t.walkable.copy()
    walk[:, 100] = False  # a wall: cells east of x = 100 m are another walkable area (NoRoute rows)
    t.walkable = walk
    t.save(d)
    return d


@pytest.fixture(scope="module")
def pairs_csv(tmp_path_factory, twin_dir):
    """40 pairs from 6 sources (shared trees), plus rows that cannot be routed."""
    twin = Twin.load(twin_dir)
    free = np.argwhere(twin.walkable)
    rng = np.random.default_rng(4)
    west = free[free[:, 1] < 100]
    lines = ["id,start_x,start_y,end_x,end_y"]
    for s in west[rng.integers(len(west), size=6)]:
        for d in west[rng.integers(len(west), size=6)]:
            lines.append(f"p{len(lines)},{s[1] + 0.5},{s[0] + 0.5},{d[1] + 0.3},{d[0] + 0.7}")
    east = free[free[:, 1] > 100][0]
    blocked = np.argwhere(~synthetic_walk(twin))[0]
    lines += [f"across,{west[0][1] + 0.5},{west[0][0] + 0.5},{east[1] + 0.5},{east[0] + 0.5}",
              f"outside,-5,10,20,20", f"building,{blocked[1] + 0.5},{blocked[0] + 0.5},20,20",
              f"same,{west[1][1] + 0.5},{west[1][0] + 0.5},{west[1][1] + 0.5},{west[1][0] + 0.5}"]
    p = tmp_path_factory.mktemp("pairs") / "pairs.csv"
    p.write_text("\n".join(lines) + "\n")
    return p


def synthetic_walk(twin):
    w = twin.walkable.copy()
    w[:, 100] = True  # the wall is not a building
    return w


def check_rows(rows, twin_dir, pairs_csv, objective):
    twin = Twin.load(twin_dir)
    ids, xy = batch.read_pairs(pairs_csv, twin)
    assert [r["id"] for r in rows] == ids  # one row per pair, input order
    codes = set()
    for r, (a, b, c, d) in zip(rows, xy):
        try:
            ref = twin.route((a, b), (c, d), objective=objective)
        except CTMapError as e:
            assert r["error_code"] == e.code and r["cost"] is None
            codes.add(e.code)
            continue
        assert r["error_code"] == "" and r["cost"] == pytest.approx(ref.cost, rel=1e-9, abs=1e-12)
        assert r["twin_version"] == twin.version
        if objective == "shortest":
            assert r["length_m"] == pytest.approx(ref.length_m, rel=1e-12)
        assert tuple(r["geometry"][0]) == tuple(ref.path_m[0]) and tuple(r["geometry"][-1]) == tuple(ref.path_m[-1])
    assert codes == {"NoRoute", "OutOfBounds", "InsideBuilding"}


@pytest.fixture(scope="module")
def dask_processes(tmp_path_factory):
    """A real ``dask scheduler`` and two ``dask worker`` processes on 127.0.0.1."""
    d = tmp_path_factory.mktemp("dask")
    sched_file = d / "scheduler.json"
    env = dict(os.environ)
    procs = [subprocess.Popen([DASK, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
                               "--scheduler-file", str(sched_file)], env=env, cwd=d,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    try:
        for _ in range(600):
            if sched_file.exists() and sched_file.stat().st_size:
                break
            time.sleep(0.1)
        address = json.loads(sched_file.read_text())["address"]
        for _ in range(2):
            procs.append(subprocess.Popen([DASK, "worker", address, "--nthreads", "1", "--no-dashboard",
                                           "--local-directory", str(d)], env=env, cwd=d,
                                          stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(address, timeout="60s") as c:
            c.wait_for_workers(2, timeout=120)
        yield address
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_route_batch_on_a_real_scheduler_and_two_workers(dask_processes, twin_dir, pairs_csv, tmp_path):
    from distributed import Client

    out = tmp_path / "routes.parquet"
    res = run("route-batch", twin_dir, "--pairs", pairs_csv, "--out", out, "--scheduler", dask_processes)
    assert res.exit_code == 0, res.output
    assert " of 40 pairs" in res.output
    rows = pq.read_table(out).to_pylist()
    for r in rows:  # the file's geometry is WKB; compare through shapely
        if r["geometry"] is not None:
            import shapely

            r["geometry"] = np.asarray(shapely.from_wkb(r["geometry"]).coords)
    check_rows(rows, twin_dir, pairs_csv, "inverse-signal")
    with Client(dask_processes) as c:  # both workers took partitions
        assert len(c.scheduler_info(n_workers=-1)["workers"]) == 2
    ids, xy = batch.read_pairs(pairs_csv, Twin.load(twin_dir))
    rows = batch.route_batch(twin_dir, ids, xy, "shortest", scheduler=dask_processes)
    check_rows(rows, twin_dir, pairs_csv, "shortest")


def test_route_batch_on_an_embedded_local_cluster(twin_dir, pairs_csv, tmp_path):
    ids, xy = batch.read_pairs(pairs_csv, Twin.load(twin_dir))
    seen = []
    rows = batch.route_batch(twin_dir, ids, xy, "widest", workers=1, progress=seen.append)
    check_rows(rows, twin_dir, pairs_csv, "widest")
    assert seen[0].startswith("Dask: local cluster, 1 workers, dashboard ")
    assert "40/40 pairs" in seen[-1]


def test_partitions_keep_each_source_whole_and_cover_every_row():
    rng = np.random.default_rng(0)
    src = rng.integers(0, 30, size=(300, 2)).astype(float) + 0.5
    xy = np.concatenate([src, rng.uniform(0, 30, size=(300, 2))], axis=1)
    parts = batch.partitions(xy, 1.0, 7)
    assert sorted(np.concatenate(parts).tolist()) == list(range(300)) and len(parts) <= 7
    owner = {}
    for k, p in enumerate(parts):
        for i in p:
            assert owner.setdefault(tuple(src[i]), k) == k


@pytest.mark.parametrize("body, where", [
    ("id,start_x,start_y,end_x,end_y\na,1,2,3,4\nb,1,abc,3,4\n", "line 3: start_y is 'abc'"),
    ("id,start_x,start_y,end_x\na,1,2,3\n", "needs columns"),
    ("start_x,start_y,end_x,end_y\n1,2,3,4\n", "no 'id' column"),
    ("id,start_x,start_y,end_x,end_y\na,1,2,3,4\na,1,2,3,4\n", "id 'a' appears more than once"),
    ("id,start_x,start_y,end_x,end_y\na,1,2,3\n", "line 2: end_y is 'missing'"),
])
def test_a_malformed_pairs_file_is_refused_with_its_line(twin_dir, tmp_path, body, where):
    p = tmp_path / "bad.csv"
    p.write_text(body)
    out = tmp_path / "out.parquet"
    res = run("route-batch", twin_dir, "--pairs", p, "--out", out, "--workers", "1")
    assert res.exit_code == 2 and "InvalidInput" in res.output and where in res.output, res.output
    assert "Traceback" not in res.output and not out.exists()


def test_an_unreachable_scheduler_is_one_line_naming_it_and_writes_nothing(twin_dir, pairs_csv, tmp_path, monkeypatch):
    from ctmap import cluster

    monkeypatch.setattr(cluster, "CONNECT_TIMEOUT_S", 2)  # the same refusal, sooner
    out = tmp_path / "out.parquet"
    res = run("route-batch", twin_dir, "--pairs", pairs_csv, "--out", out, "--scheduler", "tcp://127.0.0.1:9")
    assert res.exit_code == 2 and "ClusterUnavailable" in res.output and "tcp://127.0.0.1:9" in res.output
    assert not out.exists() and "Traceback" not in res.output
    with pytest.raises(ClusterUnavailable):
        batch.route_batch(twin_dir, ["a"], np.array([[1.0, 1, 2, 2]]), scheduler="127.0.0.1:9")


def test_parquet_input_wgs84_columns_and_the_local_crs(small_twin_dir, tmp_path):
    import pyarrow as pa

    twin = Twin.load(small_twin_dir)
    crs = batch.local_crs(twin)
    pts = np.array([[10.0, 20.0], [150.0, 90.0]])
    tr = Transformer.from_crs(crs, "EPSG:4326", always_xy=True)
    assert np.allclose(np.stack(tr.transform(pts[:, 0], pts[:, 1]), -1), twin.local_to_wgs84(pts), atol=1e-9)
    ll = twin.local_to_wgs84(pts)
    p = tmp_path / "pairs.parquet"
    pq.write_table(pa.table({"id": ["a"], "start_lon": [ll[0, 0]], "start_lat": [ll[0, 1]],
                             "end_lon": [ll[1, 0]], "end_lat": [ll[1, 1]]}), p)
    ids, xy = batch.read_pairs(p, twin)
    assert ids == ["a"] and np.allclose(xy, pts.reshape(1, 4), atol=1e-6)
    junk = tmp_path / "junk.parquet"
    junk.write_bytes(b"not parquet")
    with pytest.raises(InvalidInput, match="not a readable Parquet"):
        batch.read_pairs(junk, twin)


def test_geoparquet_records_the_frame(tmp_path, small_twin_dir):
    twin = Twin.load(small_twin_dir)
    main = np.argwhere(twin.grid().main_component)
    (ay, ax), (by, bx) = main[0], main[-1]
    r = twin.route((ax + 0.5, ay + 0.5), (bx + 0.5, by + 0.5), objective="shortest")
    rows = [batch.row("a", "shortest", r, twin.version), batch.row("b", "shortest", InsideBuilding("x"), 1)]
    out = batch.write_geoparquet(rows, tmp_path / "r.parquet", twin)
    geo = json.loads(pq.read_schema(out).metadata[b"geo"])
    col = geo["columns"]["geometry"]
    assert geo["primary_column"] == "geometry" and col["encoding"] == "WKB"
    assert "CTMap local frame" in col["crs"]["name"]
    assert not list(tmp_path.glob(".r.parquet*"))  # no temporary left behind
    table = pq.read_table(out)
    assert table.column("error_code").to_pylist() == ["", "InsideBuilding"]
    import shapely

    line = shapely.from_wkb(table.column("geometry")[0].as_py())
    assert np.allclose(np.asarray(line.coords), r.path_m) and table.column("geometry")[1].as_py() is None


def test_dataset_on_dask_gives_the_same_records(dask_processes, tmp_path, synthetic):
    from ctmap.semantic.dataset import build_dataset
    from ctmap.twin.synthetic import synthetic_twin

    d = tmp_path / "twin"
    synthetic.copy().save(d)
    twin = Twin.load(d)
    serial = build_dataset(twin, pairs=40, seed=2, out=tmp_path / "serial")
    on_dask = build_dataset(twin, pairs=40, seed=2, out=tmp_path / "dask", scheduler=dask_processes)
    for name in ("train.jsonl", "test.jsonl"):
        assert (tmp_path / "serial" / name).read_text() == (tmp_path / "dask" / name).read_text()
    assert serial["records"] == on_dask["records"]
    with pytest.raises(CTMapError, match="needs a saved twin"):
        build_dataset(synthetic_twin(nx=40, ny=30, n_buildings=2, n_bs=1, seed=1), pairs=5, seed=0, workers=1)


def test_route_batch_along_the_streets_equals_the_planner_per_pair(small_twin_dir, twin_dir, tmp_path):
    """A twin with a street network batches along it by default (as ``ctmap route`` does): every row
    equals :func:`plan_routes` in network mode, a point far from every street is a NoSegment row, and
    ``--mode grid`` gives the grid's rows; a twin without streets refuses ``--mode network``."""
    from ctmap.twin.planner import plan_routes

    twin = Twin.load(small_twin_dir)
    assert twin.has_network
    net = twin.network()
    rng = np.random.default_rng(8)
    ends = net.xy[rng.integers(len(net.xy), size=(12, 2))] + rng.uniform(-3, 3, (12, 2, 2))
    lines = ["id,start_x,start_y,end_x,end_y"] + [f"n{i},{a[0]},{a[1]},{b[0]},{b[1]}" for i, (a, b) in enumerate(ends)]
    lines.append("nowhere,-400,-400,10,10")
    p = tmp_path / "pairs.csv"
    p.write_text("\n".join(lines) + "\n")
    out = tmp_path / "net.parquet"
    res = run("route-batch", small_twin_dir, "--pairs", p, "--out", out, "--workers", "1", "--objective", "shortest")
    assert res.exit_code == 0, res.output
    rows = pq.read_table(out).to_pylist()
    ids, xy = batch.read_pairs(p, twin)
    assert [r["id"] for r in rows] == ids
    for r, (a, b, c, d) in zip(rows, xy):
        try:
            ref = plan_routes(twin, (a, b), (c, d), "shortest", mode="network")[0]
        except CTMapError as e:
            assert r["error_code"] == e.code and r["cost"] is None
            continue
        assert r["error_code"] == "" and r["cost"] == pytest.approx(ref.cost, rel=1e-9, abs=1e-12)
        assert r["length_m"] == pytest.approx(ref.length_m, rel=1e-9)
    assert rows[-1]["error_code"] == "NoSegment"
    grid_rows = batch.route_batch(small_twin_dir, ids[:3], xy[:3], "shortest", workers=1, mode="grid")
    for r, (a, b, c, d) in zip(grid_rows, xy[:3]):
        try:
            ref = twin.route((a, b), (c, d), objective="shortest")
        except CTMapError as e:
            assert r["error_code"] == e.code
            continue
        assert r["cost"] == pytest.approx(ref.cost, rel=1e-9)
    res = run("route-batch", twin_dir, "--pairs", p, "--out", tmp_path / "x.parquet", "--workers", "1", "--mode", "network")
    assert res.exit_code != 0 and "no street network" in res.output and "Traceback" not in res.output
    assert not (tmp_path / "x.parquet").exists()
