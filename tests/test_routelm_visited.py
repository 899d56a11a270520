"""Memory of the whole way (``Preset.visited``): each move also sees whether it leads back near any earlier
waypoint of the route; written by the packer in training and by the decoders' reader."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest


def _model(synthetic, **memory):
    """A tiny untrained agnostic model with move features and ``memory`` (default: ``visited=True``),
    its move scores made non-trivial."""
    import torch

    from ctmap.routelm import PRESETS, RouteTokenizer, build_model
    from ctmap.routelm.observe import cell_features

    tok = RouteTokenizer(1024, 1024, ["route", "from", "to"], max_step=10)
    p = dataclasses.replace(PRESETS["tiny"], agnostic=True, move_features=True, previous=True,
                            **(memory or {"visited": True}))
    model = build_model(tok, p, n_positions=128)
    model.set_features(cell_features(synthetic.walkable, synthetic.rss_dbm), synthetic.walkable)
    with torch.no_grad():
        model.move_query.weight.normal_(0.0, 0.5)
    model.eval()
    return tok, model


def test_visited_scalar_is_nearness_to_any_earlier_waypoint(synthetic):
    """The last scalar of every move, against a brute-force count: 1 when the move's end lies within half
    the longest move of one of the earlier waypoints, else 0 (and 0 everywhere with none)."""
    import torch

    tok, model = _model(synthetic)
    r = model.reach
    rng = np.random.default_rng(3)
    free = np.argwhere(synthetic.walkable)
    cells = free[rng.choice(len(free), 6, replace=False)]  # (iy, ix)
    seen = []
    for iy, ix in cells:  # a few earlier waypoints near each, one far, padding
        pts = [(max(0, ix + int(a)), max(0, iy + int(b))) for a, b in rng.integers(-12, 13, (3, 2))]  # waypoints are on the map
        pts += [(ix + 400, iy), (-1, -1)]
        seen.append(pts)
    seen_t = torch.tensor(seen)
    seen_t[:, -1] = -1
    got = model.move_scalars(torch.from_numpy(cells[:, 1]), torch.from_numpy(cells[:, 0]), torch.zeros(6, dtype=torch.long),
                             torch.full((6,), 50), seen=seen_t)[..., -1].numpy()
    for (iy, ix), pts, row in zip(cells, seen, got):
        for k, (dx, dy) in enumerate(tok.moves):
            want = any(np.hypot(ix + dx - px, iy + dy - py) <= r / 2 for px, py in pts[:-1])
            assert row[k] == float(want), ((ix, iy), (dx, dy))
    assert got.sum() > 0 and (got == 0).sum() > 0  # both kinds of move occur
    none = model.move_scalars(torch.from_numpy(cells[:, 1]), torch.from_numpy(cells[:, 0]), torch.zeros(6, dtype=torch.long),
                              torch.full((6,), 50))[..., -1]
    assert float(none.abs().sum()) == 0.0


def test_packer_writes_each_groups_earlier_waypoints():
    from ctmap.routelm.batches import pack_markov

    # prompt of 3 tokens + header; waypoints X Y DX DY M (X in 100.., Y in 200..)
    seq = [1, 2, 3, 9, 101, 201, 7, 7, 50, 102, 202, 7, 7, 51, 103, 203, 7, 7, 52]
    batch = pack_markov([(seq, 3)], 0, [(100, 200)], lambda ids: (np.asarray(ids) >= 100) & (np.asarray(ids) < 200))
    v = batch["visited"].tolist()
    assert v[0] == [[-1, -1], [-1, -1]]  # the start: nothing before it
    assert v[1] == [[101, 201], [-1, -1]]
    assert v[2] == [[101, 201], [102, 202]]


def trained_with(tmp_path_factory, synthetic, route_data, **memory):
    """``(model dir, run)`` of the tiny preset, map-agnostic with sight, move features and ``memory``."""
    from ctmap.routelm import PRESETS, train

    m = tmp_path_factory.mktemp("memory") / "M"
    p = dataclasses.replace(PRESETS["tiny"], agnostic=True, sight=True, move_features=True, previous=True, **memory)
    return m, train(synthetic, route_data, m, preset=p, progress=lambda s: None)


@pytest.fixture(scope="module")
def with_visited(tmp_path_factory, synthetic, route_data):
    return trained_with(tmp_path_factory, synthetic, route_data, visited=True)


def test_free_decoding_reads_the_way_so_far(with_visited, route_data, synthetic, monkeypatch):
    """Trained with the memory, the model is read by free decoding with every earlier waypoint of its own
    route (checked on the rows it is given), and its loss fell."""
    from ctmap.fileio import read_jsonl
    from ctmap.routelm import load_model, predict
    from ctmap.routelm.observe import ObservingLM
    from ctmap.semantic.routetext import parse_route_text

    m, run = with_visited
    assert run["preset"]["visited"] and run["final_loss"] < run["first_loss"]
    assert load_model(m).model.visited
    rows = []
    orig = ObservingLM.forward

    def spy(self, input_ids, came_from=None, visited=None, **kw):
        if visited is not None:
            rows.append(visited.tolist())
        return orig(self, input_ids, came_from=came_from, visited=visited, **kw)

    monkeypatch.setattr(ObservingLM, "forward", spy)
    rec = read_jsonl(route_data / "test.jsonl")[0]
    pred = predict([rec], m, "free", twin=synthetic)[0]
    wp = [tuple(w) for w in parse_route_text(pred["text"])] if pred.get("text") else []
    assert rows, "the reader gave the model no way so far"
    tok = load_model(m).tok
    longest = max(rows, key=lambda r: sum(c[0] >= 0 for c in r[0]))[0]
    cells = [(x - tok.x0, y - tok.y0) for x, y in longest if x >= 0]
    assert cells[0] == tuple(rec["meta"]["start"])
    if len(wp) > 2:  # the route it wrote is the way it was given, in order
        assert cells == wp[:len(cells)]


def test_constrained_decoding_with_the_memory_routes(with_visited, route_data, synthetic):
    from ctmap.fileio import read_jsonl
    from ctmap.routelm import predict
    from ctmap.routing import rasterize_polyline, validate_cells
    from ctmap.semantic.routetext import parse_route_text

    recs = read_jsonl(route_data / "test.jsonl")[:2]
    for rec, p in zip(recs, predict(recs, with_visited[0], "constrained", twin=synthetic, beam=2)):
        wp = parse_route_text(p["text"])
        assert tuple(wp[-1]) == tuple(rec["meta"]["end"])
        assert validate_cells(synthetic.grid(), rasterize_polyline(wp)) is None


def test_visited_without_its_prerequisites_is_refused():
    from ctmap.errors import InvalidQuery
    from ctmap.routelm import PRESETS, RouteTokenizer, build_model

    tok = RouteTokenizer(64, 64, ["route"], max_step=4)
    for bad in (dict(move_features=False), dict(move_features=True, markov=False)):
        with pytest.raises(InvalidQuery, match="visited=True needs"):
            build_model(tok, dataclasses.replace(PRESETS["tiny"], agnostic=True, visited=True, **bad), n_positions=64)
