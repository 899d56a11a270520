"""A map-agnostic route model (``Preset.agnostic``): no absolute coordinates in its inputs, any twin."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from ctmap.errors import InvalidInput


def _move_logits(rm, start, end, feats):
    """The model's scores of the first move from ``start`` towards ``end`` with the observations ``feats``."""
    import torch

    from ctmap.semantic.routetext import SYSTEM_PROMPT, user_query

    rm.model.set_features(feats, np.ones(feats.shape[:2], bool))
    msgs = [{"role": "system", "content": SYSTEM_PROMPT}, {"role": "user", "content": user_query(start, end)}]
    ids = rm.tok.encode_prompt(msgs) + [rm.tok.hdr_rss_id] + rm.tok.waypoint_ids(*start, end)
    with torch.no_grad():
        return rm.model(input_ids=torch.tensor([ids])).logits[0, -1].numpy()


def test_agnostic_tokenizer_spans_a_fixed_size_whatever_the_twin(agnostic, synthetic):
    from ctmap.routelm import load_model
    from ctmap.routelm.tokenizer import AGNOSTIC_SPAN

    m, run = agnostic
    rm = load_model(m)
    assert run["preset"]["agnostic"] and run["preset"]["sight"] and rm.observes
    assert (rm.tok.nx, rm.tok.ny) == (AGNOSTIC_SPAN, AGNOSTIC_SPAN) != synthetic.walkable.shape[::-1]


def test_agnostic_model_sees_offsets_and_observations_not_positions(agnostic, synthetic):
    """The same query moved across the map (the same offset to the goal, the same view) is scored
    the same by the agnostic model; its observations and the offset still change the scores. A
    model that reads coordinates (untrained copy of the default kind) scores the two differently."""
    from ctmap.routelm import PRESETS, build_model, load_model
    from ctmap.routelm.observe import N_FEATURES

    m, _ = agnostic
    rm = load_model(m)
    flat = np.zeros((90, 120, N_FEATURES), np.float32)
    a = _move_logits(rm, (10, 20), (40, 50), flat)
    b = _move_logits(rm, (70, 30), (100, 60), flat)  # translated by (60, 10)
    np.testing.assert_allclose(a, b, atol=1e-5)
    c = _move_logits(rm, (70, 30), (100, 20), flat)  # another offset
    assert not np.allclose(a, c, atol=1e-4)
    view = flat.copy()
    view[30, 70] = 1.0  # another observation at the start
    assert not np.allclose(b, _move_logits(rm, (70, 30), (100, 60), view), atol=1e-4)
    rm.model.set_features(flat, np.ones(flat.shape[:2], bool))

    coords = dataclasses.replace(rm, model=build_model(rm.tok, PRESETS["tiny"], n_positions=rm.n_positions))
    coords.model.set_features(np.zeros((rm.tok.ny, rm.tok.nx, N_FEATURES), np.float32))
    big = np.zeros((rm.tok.ny, rm.tok.nx, N_FEATURES), np.float32)
    assert not np.allclose(_move_logits(coords, (10, 20), (40, 50), big),
                           _move_logits(coords, (70, 30), (100, 60), big), atol=1e-5)


def test_agnostic_model_routes_on_a_twin_it_never_saw(agnostic, other_twin, tmp_path):
    """Trained on one twin, the agnostic model decodes legal routes on a twin of another size."""
    from ctmap.fileio import read_jsonl
    from ctmap.routelm import load_model, predict
    from ctmap.routing import rasterize_polyline, validate_cells
    from ctmap.semantic.dataset import build_dataset
    from ctmap.semantic.routetext import parse_route_text

    m, _ = agnostic
    build_dataset(other_twin, pairs=30, seed=1, out=tmp_path / "D")
    recs = read_jsonl(tmp_path / "D" / "test.jsonl")[:3]
    assert recs
    preds = predict(recs, m, "constrained", twin=other_twin, beam=1)
    for rec, p in zip(recs, preds):
        wp = parse_route_text(p["text"])
        assert tuple(wp[0]) == tuple(rec["meta"]["start"])
        assert validate_cells(other_twin.grid(), rasterize_polyline(wp)) is None
    assert load_model(m).bounds == (150, 70)


def test_a_model_of_one_twin_size_refuses_another_with_the_way_out(synthetic, other_twin):
    from ctmap.routelm import PRESETS, RouteTokenizer, build_model
    from ctmap.routelm.observe import cell_features

    tok = RouteTokenizer(120, 90, ["route"])
    model = build_model(tok, PRESETS["tiny"], n_positions=64)
    model.set_features(cell_features(synthetic.walkable, synthetic.rss_dbm))  # its own size: fine
    with pytest.raises(InvalidInput, match="120 x 90|90 x 120") as e:
        model.set_features(cell_features(other_twin.walkable, other_twin.rss_dbm))
    assert "agnostic" in str(e.value)


@pytest.fixture(scope="module")
def other_data(tmp_path_factory, other_twin):
    from ctmap.semantic.dataset import build_dataset

    d = tmp_path_factory.mktemp("agn_other") / "D"
    build_dataset(other_twin, pairs=60, seed=2, out=d)
    return d


def test_area_batches_keep_each_batch_in_one_area():
    from ctmap.routelm.train import _area_batches

    areas = [list(range(0, 37)), list(range(37, 50)), list(range(50, 51))]
    lengths = list(np.random.default_rng(0).integers(5, 50, 51))
    batches = _area_batches(areas, lengths, 8, np.random.default_rng(1))
    assert sorted(i for b in batches for i in b) == list(range(51))
    assert all(len({next(k for k, ix in enumerate(areas) if i in ix) for i in b}) == 1 for b in batches)
    assert len(batches) == 5 + 2 + 1


def test_training_on_two_areas_and_adapting_to_a_third(agnostic, route_data, synthetic, other_twin, other_data,
                                                       tmp_path):
    """Two areas train one agnostic model (each read with its own twin); a trained agnostic model
    adapted to an area starts from its weights: its first loss there is far below a fresh model's."""
    from ctmap.routelm import PRESETS, load_model, train

    tiny = dataclasses.replace(PRESETS["tiny"], agnostic=True, epochs=2)
    m2, _ = agnostic
    both = train(synthetic, route_data, tmp_path / "M2", preset=tiny, also=[(other_twin, other_data)], progress=lambda s: None)
    assert both["also"] and both["also"][0]["n_train"] > 0 and both["final_loss"] < both["first_loss"]
    assert load_model(tmp_path / "M2").tok.nx == load_model(m2).tok.nx

    fresh = train(other_twin, other_data, tmp_path / "F", preset=dataclasses.replace(tiny, epochs=1),
                  progress=lambda s: None)
    quick = dataclasses.replace(PRESETS["adapt"], epochs=1, threads=1)
    adapted = train(other_twin, other_data, tmp_path / "A", preset=quick, init_model=m2, progress=lambda s: None)
    assert adapted["init_model"] == str(m2.resolve())
    assert adapted["preset"]["n_embd"] == PRESETS["tiny"].n_embd  # the architecture of the model it adapts
    assert adapted["first_loss"] < 0.6 * fresh["first_loss"]
    assert load_model(tmp_path / "A").tok.words == load_model(m2).tok.words


def test_several_areas_or_adaptation_need_a_map_agnostic_model(agnostic, synthetic, other_twin, other_data, tmp_path):
    import json
    import shutil

    from ctmap.errors import InvalidQuery
    from ctmap.routelm import PRESETS, train

    model_abs = tmp_path / "M_abs"  # the agnostic model's files, its run saying it reads coordinates
    shutil.copytree(agnostic[0], model_abs)
    run = json.loads((model_abs / "run.json").read_text())
    (model_abs / "run.json").write_text(json.dumps({**run, "preset": {**run["preset"], "agnostic": False}}))
    with pytest.raises(InvalidQuery, match="map-agnostic"):
        train(synthetic, other_data, tmp_path / "X", preset="tiny", also=[(other_twin, other_data)])
    with pytest.raises(InvalidQuery, match="map-agnostic"):
        train(other_twin, other_data, tmp_path / "Y", preset=PRESETS["adapt"], init_model=model_abs)


def test_sight_bits_are_the_harness_verdict_on_each_move(synthetic):
    """A model with sight sees, for every move from a waypoint, whether the harness would accept that
    one segment (validate_cells of its rasterised line): checked on every move from 60 cells, those
    next to buildings and the map's edge among them."""
    import torch

    from ctmap.routelm import PRESETS, RouteTokenizer, build_model
    from ctmap.routelm.observe import cell_features
    from ctmap.routing import rasterize_polyline, validate_cells

    tok = RouteTokenizer(1024, 1024, ["route"], max_step=10)
    model = build_model(tok, dataclasses.replace(PRESETS["tiny"], agnostic=True, sight=True), n_positions=64)
    walk = synthetic.walkable
    model.set_features(cell_features(walk, synthetic.rss_dbm), walk)
    grid = synthetic.grid()
    rng = np.random.default_rng(3)
    free = np.argwhere(walk)
    edge = free[(free[:, 0] < 3) | (free[:, 1] < 3)][:10]
    near = free[[i for i in rng.permutation(len(free)) if not walk[max(0, free[i][0] - 2):free[i][0] + 3,
                                                                   max(0, free[i][1] - 2):free[i][1] + 3].all()][:25]]
    cells = np.concatenate([edge, near, free[rng.choice(len(free), 25, replace=False)]])
    seen = model.in_sight(torch.from_numpy(cells[:, 1]), torch.from_numpy(cells[:, 0])).numpy()
    blocked = 0
    for (iy, ix), row in zip(cells, seen):
        for k, (dx, dy) in enumerate(tok.moves):
            if (dx, dy) == (0, 0):
                continue
            ok = validate_cells(grid, rasterize_polyline([(ix, iy), (ix + dx, iy + dy)])) is None
            assert bool(row[k]) == ok, ((ix, iy), (dx, dy))
            blocked += not ok
    assert blocked > 500  # the cells were chosen where many moves are blocked
    with pytest.raises(InvalidInput, match="walkable mask"):
        model.set_features(cell_features(walk, synthetic.rss_dbm))
