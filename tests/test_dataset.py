"""The paper's dataset: pairs, records, lossless waypoints, variants, atomic files."""

import json
import re

import numpy as np
import pytest

from ctmap.errors import InvalidQuery
from ctmap.fileio import read_jsonl
from ctmap.routing import path_cost, rasterize_polyline, validate_cells
from ctmap.semantic.dataset import build_dataset
from ctmap.semantic.routetext import (
    SYSTEM_PROMPT,
    assistant_text,
    format_route_text,
    parse_route_text,
    simplify_route,
    user_text,
)


@pytest.fixture(scope="module")
def ds(synthetic, tmp_path_factory):
    out = tmp_path_factory.mktemp("ds") / "D"
    meta = build_dataset(synthetic, pairs=150, seed=3, out=out)
    return out, meta


def test_files_and_split(ds):
    out, meta = ds
    train, val, test = (read_jsonl(out / f"{k}.jsonl") for k in ("train", "val", "test"))
    assert (len(train), len(val), len(test)) == (105, 15, 30) == (meta["train"], meta["val"], meta["test"])
    assert meta["split"]["rule"] == "source"  # the default: whole sources to one side
    for name, recs in (("train", train), ("val", val), ("test", test)):
        assert {r["meta"]["split"] for r in recs} == {name}
    train = train + val
    disk = json.loads((out / "metadata.json").read_text())
    assert disk["seed"] == 3 and disk["twin_version"] == 1 and disk["objective"] == "inverse-signal"
    assert len(disk["records"]) == 150 and {"length_m", "total_rss_dbm"} <= set(disk["records"][0])
    pairs = [frozenset(map(tuple, (r["meta"]["start"], r["meta"]["end"]))) for r in train + test]
    assert len(set(pairs)) == len(pairs)  # no duplicates, not even reversed
    assert not {frozenset(map(tuple, (r["meta"]["start"], r["meta"]["end"]))) for r in train} & \
        {frozenset(map(tuple, (r["meta"]["start"], r["meta"]["end"]))) for r in test}
    assert len({r["id"] for r in train + test}) == 150
    assert not list(out.parent.glob(".D.tmp-*"))


def test_record_format(ds, synthetic):
    out, _ = ds
    rec = read_jsonl(out / "test.jsonl")[0]
    roles = [m["role"] for m in rec["messages"]]
    assert roles == ["system", "user", "assistant"] and rec["messages"][0]["content"] == SYSTEM_PROMPT
    (xs, ys), (xd, yd) = rec["meta"]["start"], rec["meta"]["end"]
    assert user_text(rec) == f"Find the strongest-signal path from ({xs}, {ys}) to ({xd}, {yd}) using mmWave coverage data."
    assert assistant_text(rec).startswith("Route (x, y, RSS dBm): (")
    for key in ("objective", "length_m", "total_rss_dbm", "cum_power_mw", "n_cells", "n_waypoints", "twin_version",
                "seed", "variant"):
        assert key in rec["meta"]


def test_waypoints_are_lossless_and_match_the_planner(ds, synthetic):
    out, _ = ds
    grid = synthetic.grid()
    recs = read_jsonl(out / "train.jsonl") + read_jsonl(out / "test.jsonl")
    for rec in recs:
        wp = parse_route_text(assistant_text(rec))
        cells = rasterize_polyline(wp)
        assert validate_cells(grid, cells) is None
        assert len(cells) == rec["meta"]["n_cells"] and len(wp) == rec["meta"]["n_waypoints"]
        seg = np.hypot(*np.diff(wp, axis=0).T)
        assert seg.max() <= 10.0 + 1e-9
        # RSS values in the text are the grid's, to one decimal
        rss = [float(v) for v in re.findall(r", (-?\d+\.\d)\)", assistant_text(rec))]
        assert np.allclose(rss, grid.rss_dbm[wp[:, 1], wp[:, 0]], atol=0.051)
    for rec in recs[:15]:  # the same route the planner gives for that pair, cell for cell
        planned = grid.route_cells(tuple(rec["meta"]["start"]), tuple(rec["meta"]["end"]), "inverse-signal").cells
        got = rasterize_polyline(parse_route_text(assistant_text(rec)))
        assert path_cost(grid, got, "inverse-signal") == pytest.approx(path_cost(grid, planned, "inverse-signal"), rel=1e-9)


def test_pairs_are_stratified(ds):
    _, meta = ds
    counts = meta["pairs_per_bin"]
    assert sum(counts) == 150 and min(counts) >= 20  # five equal bins of 30, give or take empty annuli
    lo, hi = meta["distance_bins_m"][0], meta["distance_bins_m"][-1]
    assert hi > lo > 0


def test_simplify_route_properties(synthetic):
    grid = synthetic.grid()
    rng = np.random.default_rng(1)
    walk = np.argwhere(synthetic.walkable)
    for _ in range(30):
        a, b = walk[rng.integers(len(walk), size=2)]
        try:
            cells = grid.route_cells((a[1], a[0]), (b[1], b[0]), "inverse-signal").cells
        except Exception:
            continue
        for spacing in (1.0, 3.0, 10.0, 40.0):
            wp = simplify_route(cells, 1.0, spacing)
            assert np.array_equal(rasterize_polyline(wp), cells)
            if len(wp) > 1:
                assert np.hypot(*np.diff(wp, axis=0).T).max() <= max(spacing, np.sqrt(2)) + 1e-9
        assert len(simplify_route(cells, 1.0, 1.0)) == len(cells)
    # a straight run of 25 cells at 10 m spacing: 4 waypoints
    run = np.stack([np.arange(25), np.full(25, 3)], axis=1)
    assert np.array_equal(rasterize_polyline(simplify_route(run, 1.0, 10.0)), run)
    assert len(simplify_route(run, 1.0, 10.0)) == 4


def test_variants_share_pairs(synthetic, tmp_path):
    full = build_dataset(synthetic, pairs=40, seed=5, out=tmp_path / "full")
    grid = synthetic.grid()
    for variant in ("no_system", "no_rss", "shortest_targets"):
        meta = build_dataset(synthetic, pairs=40, seed=5, out=tmp_path / variant, variant=variant)
        assert [r["start"] for r in meta["records"]] == [r["start"] for r in full["records"]]
        assert [r["split"] for r in meta["records"]] == [r["split"] for r in full["records"]]
        rec = read_jsonl(tmp_path / variant / "test.jsonl")[0]
        if variant == "no_system":
            assert [m["role"] for m in rec["messages"]] == ["user", "assistant"]
        if variant == "no_rss":
            assert assistant_text(rec).startswith("Route (x, y): (") and "-" not in assistant_text(rec)
        if variant == "shortest_targets":
            assert rec["meta"]["objective"] == "shortest"
            for r in read_jsonl(tmp_path / variant / "train.jsonl"):
                cells = rasterize_polyline(parse_route_text(assistant_text(r)))
                best = grid.route_cells(tuple(r["meta"]["start"]), tuple(r["meta"]["end"]), "shortest").cost
                assert path_cost(grid, cells, "shortest") == pytest.approx(best)


def test_deterministic(synthetic, tmp_path):
    build_dataset(synthetic, pairs=30, seed=9, out=tmp_path / "a")
    build_dataset(synthetic, pairs=30, seed=9, out=tmp_path / "b")
    for name in ("train.jsonl", "test.jsonl"):
        assert (tmp_path / "a" / name).read_text() == (tmp_path / "b" / name).read_text()


def test_bad_options_and_atomicity(synthetic, tmp_path, monkeypatch):
    out = tmp_path / "D"
    build_dataset(synthetic, pairs=20, seed=0, out=out)
    before = (out / "train.jsonl").read_text()
    for kw in ({"variant": "bogus"}, {"objective": "fastest"}, {"pairs": 0}, {"waypoint_spacing": -1}):
        with pytest.raises(InvalidQuery):
            build_dataset(synthetic, **{"pairs": 20, "seed": 1, "out": out, **kw})
    # a crash while writing leaves the previous dataset intact and no temporary directory behind
    import ctmap.semantic.dataset as dsmod

    real = dsmod.json.dumps if hasattr(dsmod, "json") else json.dumps
    calls = {"n": 0}

    def boom(*a, **k):
        calls["n"] += 1
        if calls["n"] > 5:
            raise OSError("disk full")
        return real(*a, **k)

    monkeypatch.setattr(json, "dumps", boom)
    with pytest.raises(OSError):
        build_dataset(synthetic, pairs=20, seed=1, out=out)
    monkeypatch.undo()
    assert (out / "train.jsonl").read_text() == before
    assert not list(tmp_path.glob(".D.tmp-*"))


def test_format_and_parse_roundtrip():
    wp = np.array([[40, 60], [45, 62], [620, 410]])
    t = format_route_text(wp, [-78.14, -77.0, -80.2])
    assert t == "Route (x, y, RSS dBm): (40, 60, -78.1) (45, 62, -77.0) (620, 410, -80.2)"
    assert np.array_equal(parse_route_text(t), wp)
    assert format_route_text(wp) == "Route (x, y): (40, 60) (45, 62) (620, 410)"
    assert np.array_equal(parse_route_text("Sure! Here it is: [40,60]; (45 62) (620.0, 410.9, -3)"), wp)
    assert parse_route_text("I cannot help with that.").shape == (0, 2)
    assert parse_route_text(None).shape == (0, 2)
    echo = "Find the strongest-signal path from (1, 2) to (3, 4). Route (x, y): (1, 2) (2, 3) (3, 4)"
    assert parse_route_text(echo).tolist() == [[1, 2], [2, 3], [3, 4]]


def test_one_jsonl_reader_and_one_home_of_the_route_text(tmp_path):
    """One JSONL reader (``ctmap.fileio.read_jsonl``), also under its former names, with errors that
    name the file and the line; the route-text names of the dataset and the harness are routetext's."""
    import importlib

    import ctmap.routelm as routelm
    import ctmap.semantic.dataset as dataset
    import ctmap.semantic.routetext as routetext

    # the module: `import ctmap.semantic.evaluate as x` gives the package's `evaluate`, the function
    evaluate = importlib.import_module("ctmap.semantic.evaluate")
    from ctmap.errors import InvalidInput

    assert routelm.read_records is read_jsonl and dataset.read_jsonl is read_jsonl
    for name in ("SYSTEM_PROMPT", "user_query", "format_route_text", "parse_route_text", "route_text_cells",
                 "simplify_route", "assistant_text", "user_text"):
        assert getattr(dataset, name) is getattr(routetext, name)
    assert evaluate.check_route_text is routetext.check_route_text and evaluate.record_cost is routetext.record_cost
    p = tmp_path / "r.jsonl"
    p.write_text('{"messages": []}\n\n{"id": 2}\n')
    assert read_jsonl(p) == [{"messages": []}, {"id": 2}]
    with pytest.raises(InvalidInput, match=r"r\.jsonl:3 is not a chat record"):
        read_jsonl(p, check=routetext.chat_record_problem)
    p.write_text('{"a": 1}\n[1]\n')
    with pytest.raises(InvalidInput, match=r"r\.jsonl:2 is not a JSON object"):
        read_jsonl(p)
    p.write_text('{"a": 1}\n{"a": \n')
    with pytest.raises(InvalidInput, match=r"r\.jsonl:2 is not valid JSON"):
        read_jsonl(p)
    with pytest.raises(InvalidInput, match="does not exist"):
        read_jsonl(tmp_path / "missing.jsonl")


def _sources(recs):
    return np.array([r["meta"]["start"] for r in recs], float) + 0.5


def test_source_split_keeps_test_sources_apart(synthetic, tmp_path):
    meta = build_dataset(synthetic, pairs=200, seed=1, out=tmp_path / "S", min_separation_m=15.0)
    recs = {k: read_jsonl(tmp_path / "S" / f"{k}.jsonl") for k in ("train", "val", "test")}
    test, other = _sources(recs["test"]), _sources(recs["train"] + recs["val"])
    gap = np.hypot(*(test[:, None, :] - other[None, :, :]).transpose(2, 0, 1)).min()
    assert gap >= 15.0 and meta["split"]["least_test_to_train_source_m"] == pytest.approx(gap)
    assert not {tuple(x) for x in test} & {tuple(x) for x in other}
    assert 0.15 <= meta["test"] / 200 <= 0.3 and meta["val"] > 0


def test_region_split_holds_every_test_pair_inside_the_box(synthetic, tmp_path):
    box = (60.0, 0.0, 120.0, 45.0)
    meta = build_dataset(synthetic, pairs=100, seed=2, out=tmp_path / "R", split="region", region=box)
    assert meta["split"]["rule"] == "region" and meta["split"]["region_box_m"] == list(box)

    def inside(p):
        x, y = p[0] + 0.5, p[1] + 0.5
        return box[0] <= x < box[2] and box[1] <= y < box[3]

    for k in ("train", "val", "test"):
        for r in read_jsonl(tmp_path / "R" / f"{k}.jsonl"):
            assert inside(r["meta"]["start"]) == inside(r["meta"]["end"]) == (k == "test")
    assert meta["test"] == 20 and meta["val"] == 10
    with pytest.raises(InvalidQuery, match="--region"):
        build_dataset(synthetic, pairs=20, seed=2, split="region", region=(0, 0, 500, 10))


def test_pair_split_is_the_papers_shuffle(synthetic, tmp_path):
    meta = build_dataset(synthetic, pairs=150, seed=3, split="pair", val_fraction=0.0)
    assert (meta["train"], meta["val"], meta["test"]) == (120, 0, 30) and meta["split"]["rule"] == "pair"
    with pytest.raises(InvalidQuery, match="unknown split"):
        build_dataset(synthetic, pairs=10, split="random")
    with pytest.raises(InvalidQuery, match="val_fraction"):
        build_dataset(synthetic, pairs=10, val_fraction=0.9)
