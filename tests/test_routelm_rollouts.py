"""Rollout records (:mod:`ctmap.routelm.rollouts`): the model's own walk as memory and the exact way on
that keeps off it as the label. Tested here: the packer learns only from the taught waypoint on, the
way on is the exact best route that keeps off the walk (against scipy), and training reads the records
and refuses bad ones."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from test_routing import explicit_edges, sp_dist

XR, YR = (100, 200), (200, 300)  # the toy tokenizer of the packer tests: X in 100.., Y in 200..


def _start(ids):
    ids = np.asarray(ids)
    return (ids >= XR[0]) & (ids < XR[1])


def test_packer_learns_only_from_the_taught_waypoint_and_keeps_the_walk_as_memory():
    from ctmap.routelm.batches import pack_markov

    # prompt of 3 tokens + header; waypoints X Y DX DY M, the moves 50.. carry the labels
    seq = [1, 2, 3, 9, 101, 201, 7, 7, 50, 102, 202, 7, 7, 51, 103, 203, 7, 7, 52, 2]
    every = pack_markov([(seq, 3)], 0, [XR, YR], _start)
    taught = pack_markov([(seq, 3)], 0, [XR, YR], _start, taught_from=[2])
    lab = lambda b: [[t for t in row if t != -100] for row in b["group_labels"].tolist()]  # noqa: E731
    assert lab(every) == [[7, 7, 50], [7, 7, 51], [7, 7, 52, 2]]
    assert lab(taught) == [[], [], [7, 7, 52, 2]]
    for k in ("visited", "came_from", "groups", "group_mask"):  # the walk is still read as memory
        assert taught[k].tolist() == every[k].tolist(), k
    assert taught["visited"].tolist()[2] == [[101, 201], [102, 202]]
    assert taught["prefix_labels"].tolist() == every["prefix_labels"].tolist()  # the route header


def test_taught_loss_does_not_see_the_walks_own_moves(synthetic):
    """The loss of an answer taught from waypoint 2 is the same whatever the first move was (its only
    trace is group 1's ``came_from``, and group 1 is not learned), and differs when taught from 0."""
    import torch

    from ctmap.routelm import PRESETS, RouteTokenizer, build_model
    from ctmap.routelm.batches import pack_markov
    from ctmap.routelm.model import markov_loss
    from ctmap.routelm.observe import cell_features

    tok = RouteTokenizer(1024, 1024, ["route"], max_step=10)
    p = dataclasses.replace(PRESETS["tiny"], agnostic=True, move_features=True, previous=True, visited=True)
    torch.manual_seed(0)
    model = build_model(tok, p, n_positions=128)
    model.set_features(cell_features(synthetic.walkable, synthetic.rss_dbm), synthetic.walkable)
    model.eval()
    free = np.argwhere(synthetic.walkable)
    (y0, x0) = free[len(free) // 2]
    way = [(x0, y0), (x0 + 3, y0), (x0 + 6, y0 + 1), (x0 + 9, y0 + 1)]

    def seq(first_move):
        ids = [tok.bos_id, tok.ast_id, tok.hdr_rss_id]
        for i, (x, y) in enumerate(way):
            ids += [tok.x0 + x, tok.y0 + y, tok.dx0 + (tok.nx - 1) + way[-1][0] - x, tok.dy0 + (tok.ny - 1) + way[-1][1] - y]
            if i + 1 < len(way):
                nx_, ny_ = way[i + 1]
                mv = first_move if i == 0 else (nx_ - x, ny_ - y)
                ids.append(tok.m0 + int(np.flatnonzero((tok.moves == mv).all(1))[0]))
        return ids + [tok.eos_id]

    def loss(ids, j):
        with torch.no_grad():
            return float(markov_loss(model, pack_markov([(ids, 2)], tok.pad_id, tok.derived_ranges,
                                                        tok.waypoint_start, [j])))

    a, b = seq((3, 0)), seq((-4, 5))
    assert loss(a, 2) == pytest.approx(loss(b, 2), abs=1e-6)
    assert loss(a, 0) != pytest.approx(loss(b, 0), abs=1e-4)


def test_way_on_is_the_best_route_that_keeps_off_the_walk(synthetic):
    """Against scipy's Dijkstra on an explicit graph with the walk's cells taken out: the same length
    (``shortest``), no cell of the walk but its last, a valid route of the twin."""
    from ctmap.routing import rasterize_polyline, validate_cells
    from ctmap.routelm.rollouts import way_on

    grid = synthetic.grid()
    free = np.argwhere(synthetic.walkable)
    rng = np.random.default_rng(1)
    checked = 0
    for _ in range(80):
        (ya, xa), (yb, xb) = free[rng.choice(len(free), 2, replace=False)]
        base = grid.shortest_cells((xa, ya), (xb, yb))
        if base is None or len(base) < 30:
            continue
        walk = base[: len(base) // 2: 4]  # a walk of waypoints along its first half
        goal = tuple(base[-1])
        cells, _ = way_on(grid, walk, len(walk) - 1, goal, "shortest")
        walked = set(map(tuple, rasterize_polyline(walk).tolist()))
        mask = grid.walkable.copy()
        for x, y in walked - {tuple(walk[-1])}:
            mask[y, x] = False
        us, vs, ls = explicit_edges(mask)
        ny, nx = mask.shape
        want = sp_dist(nx * ny, us, vs, ls, int(walk[-1][1] * nx + walk[-1][0]))[goal[1] * nx + goal[0]]
        if not np.isfinite(want):
            assert cells is None
            continue
        steps = np.diff(cells, axis=0)
        assert float(np.hypot(*steps.T).sum()) == pytest.approx(want, rel=1e-9)
        assert set(map(tuple, cells.tolist())) & walked == {tuple(walk[-1])}
        assert validate_cells(grid, cells) is None
        checked += 1
        if checked == 12:
            break
    assert checked >= 10


@pytest.fixture(scope="module")
def rollouts(synthetic, route_data, agnostic_visited):
    from ctmap.fileio import read_jsonl
    from ctmap.routelm import predict
    from ctmap.routelm.rollouts import rollout_records

    recs = read_jsonl(route_data / "train.jsonl")[:12]
    preds = predict(recs, agnostic_visited, "free", twin=synthetic)
    rng = np.random.default_rng(0)
    out = []
    for i, (r, p) in enumerate(zip(recs, preds)):
        out += rollout_records(synthetic.grid(), r, p["text"], 3, rng, f"r{i}")
    return recs, preds, out


@pytest.fixture(scope="module")
def agnostic_visited(tmp_path_factory, synthetic, route_data):
    from ctmap.routelm import PRESETS, train

    m = tmp_path_factory.mktemp("roll_m") / "M"
    p = dataclasses.replace(PRESETS["tiny"], epochs=2, agnostic=True, sight=True, move_features=True, previous=True,
                            visited=True)
    train(synthetic, route_data, m, preset=p, progress=lambda s: None)
    return m


def test_rollout_records_keep_the_walk_and_go_on_validly(rollouts, synthetic):
    from ctmap.routing import rasterize_polyline, validate_cells
    from ctmap.semantic.routetext import assistant_text, parse_route_text

    recs, preds, out = rollouts
    assert out, "no walk gave a state to label"
    by_id = {r["id"]: (r, p) for r, p in zip(recs, preds)}
    for rec in out:
        j, wp = rec["meta"]["teach_from"], parse_route_text(assistant_text(rec))
        orig, pred = by_id[rec["meta"]["of"]]
        walk = parse_route_text(pred["text"])
        assert (wp[:j + 1] == walk[:j + 1]).all()  # the model's own walk, as it wrote it
        assert tuple(wp[-1]) == tuple(orig["meta"]["end"]) and tuple(wp[0]) == tuple(orig["meta"]["start"])
        on = rasterize_polyline(wp[j:])
        assert validate_cells(synthetic.grid(), on) is None
        assert set(map(tuple, on.tolist())) & set(map(tuple, rasterize_polyline(wp[:j + 1]).tolist())) \
            == {tuple(wp[j])}
        assert np.hypot(*np.diff(wp[j:], axis=0).T).max() <= 10 + 1e-9  # within the waypoint spacing


def test_training_on_rollout_records_and_its_errors(rollouts, synthetic, route_data, agnostic_visited, tmp_path):
    from ctmap.errors import InvalidInput
    from ctmap.fileio import read_jsonl
    from ctmap.routelm import PRESETS, train

    _, _, out = rollouts
    d = tmp_path / "D"
    d.mkdir()
    orig = read_jsonl(route_data / "train.jsonl")[:20]
    (d / "train.jsonl").write_text("".join(json.dumps(r) + "\n" for r in out + orig))
    for name in ("val.jsonl", "metadata.json"):
        (d / name).write_text((route_data / name).read_text())
    p = dataclasses.replace(PRESETS["tiny"], epochs=1, agnostic=True)
    run = train(synthetic, d, tmp_path / "M", preset=p, init_model=agnostic_visited, progress=lambda s: None)
    assert run["n_examples"] >= len(out) and run["steps"] > 0

    bad = dict(out[0], meta=dict(out[0]["meta"], teach_from=999))
    (d / "train.jsonl").write_text(json.dumps(bad) + "\n" + "".join(json.dumps(r) + "\n" for r in orig))
    with pytest.raises(InvalidInput, match="teach_from must be a waypoint index"):
        train(synthetic, d, tmp_path / "M2", preset=p, init_model=agnostic_visited, progress=lambda s: None)
    causal = dataclasses.replace(PRESETS["tiny"], markov=False)
    (d / "train.jsonl").write_text("".join(json.dumps(r) + "\n" for r in out + orig))
    with pytest.raises(InvalidInput, match="only a Markov preset"):
        train(synthetic, d, tmp_path / "M3", preset=causal, progress=lambda s: None)
