"""Move features (``Preset.move_features``): each move's logit also reads the move's own view."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest


def _model(synthetic, **flags):
    import torch

    from ctmap.routelm import PRESETS, RouteTokenizer, build_model
    from ctmap.routelm.observe import cell_features

    tok = RouteTokenizer(1024, 1024, ["route", "from", "to"], max_step=10)
    model = build_model(tok, dataclasses.replace(PRESETS["tiny"], agnostic=True, **flags), n_positions=128)
    model.set_features(cell_features(synthetic.walkable, synthetic.rss_dbm), synthetic.walkable)
    if model.move_features:
        with torch.no_grad():  # an untrained model starts without the term: give it one to see
            model.move_query.weight.normal_(0.0, 0.5)
    model.eval()
    return tok, model


def test_move_scalars_are_what_each_move_crosses_and_gains(synthetic):
    """Every scalar of every move from 16 waypoints (edges and building corners among them), checked
    against a direct count: the cells of the move's line and corner cells, their cost (off the map
    as a dead cell), and the geometry of the move against the goal."""
    import torch

    from ctmap.routelm.observe import cell_features
    from ctmap.routing import rasterize_polyline, validate_cells
    from ctmap.routing.geometry import bresenham

    tok, model = _model(synthetic, move_features=True)
    walk = synthetic.walkable
    cost = cell_features(walk, synthetic.rss_dbm)[..., -1]
    ny, nx = walk.shape
    rng = np.random.default_rng(4)
    free = np.argwhere(walk)
    cells = np.concatenate([free[(free[:, 0] < 2) | (free[:, 1] > nx - 3)][:6],
                            free[rng.choice(len(free), 10, replace=False)]])
    goals = rng.integers(-60, 60, (len(cells), 2))
    goals[0] = (0, 0)  # a waypoint at the goal
    got = model.move_scalars(torch.from_numpy(cells[:, 1]), torch.from_numpy(cells[:, 0]),
                             torch.from_numpy(goals[:, 0]), torch.from_numpy(goals[:, 1])).numpy()
    grid = synthetic.grid()
    for (iy, ix), g, rows in zip(cells, goals, got):
        for k, (dx, dy) in enumerate(tok.moves):
            line = [tuple(c) for c in bresenham(0, 0, int(dx), int(dy))]
            crossed = set(line)
            for a, b in zip(line, line[1:]):
                if a[0] != b[0] and a[1] != b[1]:
                    crossed |= {(b[0], a[1]), (a[0], b[1])}
            crossed.discard((0, 0))
            vals = [cost[iy + cy, ix + cx] if 0 <= ix + cx < nx and 0 <= iy + cy < ny else cost.max()
                    for cx, cy in crossed]
            left = np.hypot(g[0] - dx, g[1] - dy)
            step = np.hypot(dx, dy)
            d0 = np.hypot(*g)
            legal = (dx, dy) != (0, 0) and validate_cells(grid, rasterize_polyline([(ix, iy), (ix + dx, iy + dy)])) is None
            want = [float(legal), np.mean(vals) if vals else 0.0, (d0 - left) / 10,
                    (g[0] * dx + g[1] * dy) / max(d0 * step, 1e-6), step / 10, float(left < 0.5),
                    np.log1p(left) / np.log(1025)]
            if (dx, dy) == (0, 0):
                want[0] = 1.0  # standing still is in sight: every waypoint here is walkable
            np.testing.assert_allclose(rows[k], want, rtol=1e-5, atol=1e-5, err_msg=str(((ix, iy), (dx, dy))))


def test_previous_says_which_moves_lead_back_to_the_last_waypoint(synthetic):
    """With ``previous``, a move's last scalar is 1 exactly when it ends within half the longest
    move (5 cells) of the waypoint before; 0 for every move where there is none."""
    import torch

    tok, model = _model(synthetic, move_features=True, previous=True)
    cells = torch.tensor([40, 60]), torch.tensor([30, 50])
    into = torch.tensor([tok.m_id(3, -4), -1])
    got = model.move_scalars(*cells, torch.tensor([10, 10]), torch.tensor([5, 5]), into).numpy()[..., -1]
    want = np.array([np.hypot(dx + 3, dy - 4) <= 5 for dx, dy in tok.moves], float)
    np.testing.assert_array_equal(got[0], want)
    assert want.sum() > 50 and not got[1].any()


def _ids(tok, start, end, rss):
    from ctmap.semantic.routetext import user_query

    msgs = [{"role": "user", "content": user_query(start, end)}]
    hdr = tok.hdr_rss_id if rss else tok.hdr_xy_id
    r = -80.0 if rss else None
    nxt = (start[0] + 3, start[1] + 2)
    return (tok.encode_prompt(msgs) + [hdr] + tok.waypoint_ids(*start, end, r)
            + tok.waypoint_ids(*nxt, end, r, prev=start))


@pytest.mark.parametrize("rss", [False, True])
def test_move_scores_enter_only_the_move_logits_where_a_move_is_chosen(synthetic, rss):
    """With the term switched off the logits are the model's own; switched on, they change only in
    the move columns and only where the next token is a move: after a waypoint's ``DY``, or in a
    route with signal after its ``R`` (its ``DY`` is followed by the ``R``)."""
    import torch

    tok, model = _model(synthetic, move_features=True)
    ids = _ids(tok, (30, 40), (70, 20), rss)
    with torch.no_grad():
        on = model(input_ids=torch.tensor([ids])).logits[0].numpy()
        model.move_features = False
        off = model(input_ids=torch.tensor([ids])).logits[0].numpy()
        model.move_features = True
        last = model(input_ids=torch.tensor([ids]), logits_to_keep=1).logits[0, -1].numpy()
    changed = np.flatnonzero(np.abs(on - off).max(axis=1) > 1e-6)
    kinds = [tok.kind(ids[i]) for i in changed]
    assert kinds == (["r", "r"] if rss else ["dy", "dy"])
    cols = np.flatnonzero(np.abs(on - off).max(axis=0) > 1e-6)
    assert cols.min() >= tok.m0 and cols.max() < tok.w0 and len(cols) > 400
    np.testing.assert_allclose(last, on[-1], rtol=1e-5, atol=1e-5)  # the decoders' one-column call agrees


def test_move_features_see_offsets_and_views_not_positions(synthetic):
    """On a flat map the same query moved across it scores the same; a building at one move's end changes it."""
    import torch

    tok, model = _model(synthetic, move_features=True, sight=True)
    flat = np.zeros(synthetic.walkable.shape + (model.feats.shape[2],), np.float32)
    walk = np.ones(synthetic.walkable.shape, bool)

    def last(start, end, w=walk):
        model.set_features(flat, w)
        with torch.no_grad():
            return model(input_ids=torch.tensor([_ids(tok, start, end, False)])).logits[0, -1].numpy()

    a, b = last((20, 20), (50, 50)), last((70, 30), (100, 60))
    np.testing.assert_allclose(a, b, atol=1e-5)
    wall = walk.copy()
    wall[32, 80:84] = False  # in the way of some moves of the second waypoint (73, 32)
    assert not np.allclose(b, last((70, 30), (100, 60), wall), atol=1e-4)


@pytest.fixture(scope="module")
def with_moves(tmp_path_factory, synthetic, route_data):
    from ctmap.routelm import PRESETS, train

    m = tmp_path_factory.mktemp("mf") / "M"
    p = dataclasses.replace(PRESETS["tiny"], agnostic=True, sight=True, move_features=True, previous=True)
    return m, train(synthetic, route_data, m, preset=p, progress=lambda s: None)


def _blocked_mass(m, twin, n=40):
    """Mean probability a model gives to out-of-sight first moves from random walkable cells."""
    import torch

    from ctmap.routelm import load_model
    from ctmap.routelm.observe import ObservingLM
    from ctmap.semantic.routetext import SYSTEM_PROMPT, user_query

    rm = load_model(m)
    rm.see(twin)
    rng = np.random.default_rng(7)
    free = np.argwhere(twin.walkable)
    mass = []
    for _ in range(n):
        (sy, sx), (ey, ex) = free[rng.choice(len(free), 2, replace=False)]
        msgs = [{"role": "system", "content": SYSTEM_PROMPT}, {"role": "user", "content": user_query((sx, sy), (ex, ey))}]
        ids = rm.tok.encode_prompt(msgs) + [rm.tok.hdr_xy_id] + rm.tok.waypoint_ids(int(sx), int(sy), (ex, ey))
        with torch.no_grad():
            p = torch.softmax(rm.model(input_ids=torch.tensor([ids])).logits[0, -1], -1)[rm.tok.m0:rm.tok.w0]
            seen = ObservingLM.in_sight(rm.model, torch.tensor([int(sx)]), torch.tensor([int(sy)]))[0]
        mass.append(float((p * (1 - seen)).sum() / p.sum()))
    return float(np.mean(mass))


def test_move_features_learn_the_routes_better_and_avoid_blocked_moves(with_moves, agnostic, synthetic):
    """Trained on the same records with the same schedule, the model with move features ends at a
    lower held-out loss than the one with sight alone, and gives less weight to blocked moves."""
    from ctmap.routelm import load_model

    (m, run), (m0, run0) = with_moves, agnostic
    assert run["preset"]["move_features"] and "move_features" not in run0["preset"]
    assert run["val_loss"][-1] < 0.85 * run0["val_loss"][-1]
    assert _blocked_mass(m, synthetic) < _blocked_mass(m0, synthetic)
    assert load_model(m).model.move_features


def test_a_model_with_move_features_routes_on_a_twin_it_never_saw(with_moves, other_twin, tmp_path):
    from ctmap.fileio import read_jsonl
    from ctmap.routelm import predict
    from ctmap.routing import rasterize_polyline, validate_cells
    from ctmap.semantic.dataset import build_dataset
    from ctmap.semantic.routetext import parse_route_text

    build_dataset(other_twin, pairs=30, seed=1, out=tmp_path / "D")
    recs = read_jsonl(tmp_path / "D" / "test.jsonl")[:3]
    for rec, p in zip(recs, predict(recs, with_moves[0], "constrained", twin=other_twin, beam=1)):
        wp = parse_route_text(p["text"])
        assert tuple(wp[0]) == tuple(rec["meta"]["start"]) and tuple(wp[-1]) == tuple(rec["meta"]["end"])
        assert validate_cells(other_twin.grid(), rasterize_polyline(wp)) is None


def test_adapting_a_model_with_move_features_keeps_them(with_moves, other_twin, tmp_path):
    """Adaptation takes the trained model's architecture, move features and ``previous`` included."""
    from ctmap.routelm import PRESETS, load_model, train
    from ctmap.semantic.dataset import build_dataset

    build_dataset(other_twin, pairs=40, seed=3, out=tmp_path / "D")
    quick = dataclasses.replace(PRESETS["adapt"], epochs=1, threads=1)
    run = train(other_twin, tmp_path / "D", tmp_path / "A", preset=quick, init_model=with_moves[0],
                progress=lambda s: None)
    assert run["preset"]["move_features"] and run["preset"]["previous"] and run["preset"]["sight"]
    assert run["final_loss"] < run["first_loss"]
    rm = load_model(tmp_path / "A")
    assert rm.model.move_features and rm.model.previous


@pytest.mark.parametrize("context", ["step", "route"])
def test_free_decoding_writes_the_twins_rss_and_reads_each_move_after_it(with_moves, synthetic, route_data, context,
                                                                          monkeypatch):
    """A model with move features chooses a move after a waypoint's R (or after its DY when none follows):
    free decoding writes every waypoint's R from the twin, as the constrained decoders and the training
    answers do, so every move is read at the slot it was trained at, never at the DY before an R."""
    from ctmap.fileio import read_jsonl
    from ctmap.routelm import load_model, predict
    from ctmap.routelm.decode import reader as reader_mod
    from ctmap.semantic.routetext import parse_route_text

    m, _ = with_moves
    tok = load_model(m).tok
    asked = []
    for name in ("after", "begin") if context == "step" else ():
        orig = getattr(reader_mod._Reader, name)

        def spy(self, *args, _orig=orig, _name=name):
            ids = args[1] if _name == "after" else args[0]
            asked.append(tok.kind(ids[-1]))
            return _orig(self, *args)

        monkeypatch.setattr(reader_mod._Reader, name, spy)
    recs = read_jsonl(route_data / "test.jsonl")[:4]
    for rec, p in zip(recs, predict(recs, m, "free", twin=synthetic, context=context)):
        assert p["text"].startswith("Route (x, y, RSS dBm)")
        groups = re.findall(r"\(([-\d., ]+)\)", p["text"].split(":", 1)[1])
        assert groups and all(len(g.split(",")) == 3 for g in groups)
        wp = parse_route_text(p["text"])
        rss = [float(g.split(",")[2]) for g in groups]
        want = [tok.value(tok.r_id(synthetic.rss_dbm[y, x])) for x, y in wp]
        assert rss == want
    if context == "step":
        assert asked and set(asked) == {"r"}, set(asked)  # every read ends with the waypoint's R
