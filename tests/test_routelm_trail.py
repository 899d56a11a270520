"""The trail (``Preset.trail``, :mod:`ctmap.routelm.trail`): each move sees whether its cells cross the
route so far and whether it ends on it. Checked against brute force on rasterised polylines, in the
packer (training) and in the decoders' reader (free decoding)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from test_routelm_visited import _model, trained_with

from ctmap.routing import rasterize_polyline


def brute_patch(before, here, reach):
    """The trail at ``here`` by its definition: the cells of the polyline ``before + [here]`` but ``here``."""
    out = np.zeros((2 * reach + 1,) * 2, bool)
    if len(before):
        for x, y in rasterize_polyline([tuple(p) for p in before] + [tuple(here)]).tolist():
            dx, dy = x - here[0], y - here[1]
            if (dx, dy) != (0, 0) and abs(dx) <= reach and abs(dy) <= reach:
                out[dy + reach, dx + reach] = True
    return out


def test_trail_patches_are_the_polylines_cells_around_each_waypoint():
    from ctmap.routelm.trail import trail_patch, trail_patches

    rng = np.random.default_rng(0)
    for _ in range(20):
        steps = rng.integers(-10, 11, (12, 2))
        wp = np.cumsum(np.vstack([[50, 50], steps]), axis=0)
        got = trail_patches(wp, 10)
        for i in range(len(wp)):
            want = brute_patch(wp[:i], wp[i], 10)
            assert (got[i] == want).all(), i
            assert (trail_patch(wp[:i], wp[i], 10) == want).all(), i
    back = trail_patches([(0, 0), (5, 0), (0, 0)], 10)[2]  # a walk that comes back onto its start
    assert back[10, 15] and not back[10, 10]  # the way it came is on the trail, its own cell is not


def test_trail_scalars_say_which_moves_cross_or_end_on_the_trail(synthetic):
    """The last two scalars of every move against brute force: 1 when a cell of the move's own
    polyline (its start left out) is on the trail, and 1 when its end is."""
    import torch

    from ctmap.routelm.trail import trail_patch

    tok, model = _model(synthetic, trail=True)
    rng = np.random.default_rng(2)
    free = np.argwhere(synthetic.walkable)
    here = free[rng.choice(len(free), 4, replace=False)][:, ::-1]  # (ix, iy)
    ways = [np.cumsum(np.vstack([h + rng.integers(-20, 21, 2), rng.integers(-8, 9, (5, 2))]), axis=0) for h in here]
    patches = np.stack([trail_patch(w, h, model.reach) for w, h in zip(ways, here)])
    got = model.move_scalars(torch.from_numpy(here[:, 0].copy()), torch.from_numpy(here[:, 1].copy()),
                             torch.zeros(4, dtype=torch.long), torch.full((4,), 50),
                             trail=torch.from_numpy(patches))[..., -2:].numpy()
    for h, patch, row in zip(here, patches, got):
        for k, (dx, dy) in enumerate(tok.moves):
            cells = rasterize_polyline([tuple(h), (h[0] + dx, h[1] + dy)])[1:] - h
            on = [patch[y + 10, x + 10] for x, y in cells]
            assert row[k, 0] == float(any(on)), (tuple(h), (dx, dy))
            assert row[k, 1] == float((dx, dy) != (0, 0) and patch[dy + 10, dx + 10]), (tuple(h), (dx, dy))
    assert got[..., 0].sum() > got[..., 1].sum() > 0  # moves that cross without ending on it occur
    empty = model.move_scalars(torch.from_numpy(here[:, 0].copy()), torch.from_numpy(here[:, 1].copy()),
                               torch.zeros(4, dtype=torch.long), torch.full((4,), 50))[..., -2:]
    assert float(empty.abs().sum()) == 0.0


def test_packer_writes_each_groups_trail():
    from ctmap.routelm.batches import pack_markov

    # X in 100.., Y in 200..; waypoints (1,1) (4,1) (4,5): X Y DX DY M
    seq = [1, 2, 3, 9, 101, 201, 7, 7, 50, 104, 201, 7, 7, 51, 104, 205, 7, 7, 52]
    b = pack_markov([(seq, 3)], 0, [(100, 200)], lambda ids: (np.asarray(ids) >= 100) & (np.asarray(ids) < 200),
                    trail_of=(100, 200, 10))
    wp = [(1, 1), (4, 1), (4, 5)]
    for i in range(3):
        assert (b["trail"][i].numpy() == brute_patch(wp[:i], wp[i], 10)).all(), i
    assert "trail" not in pack_markov([(seq, 3)], 0, [(100, 200)], lambda ids: (np.asarray(ids) >= 100)
                                      & (np.asarray(ids) < 200))


def test_a_trail_preset_needs_markov_and_move_features():
    from ctmap.errors import InvalidQuery
    from ctmap.routelm import PRESETS, RouteTokenizer, build_model

    tok = RouteTokenizer(64, 64, ["route"], max_step=10)
    with pytest.raises(InvalidQuery, match="trail=True needs observe, move_features and markov"):
        build_model(tok, dataclasses.replace(PRESETS["tiny"], trail=True), n_positions=64)


@pytest.fixture(scope="module")
def with_trail(tmp_path_factory, synthetic, route_data):
    return trained_with(tmp_path_factory, synthetic, route_data, trail=True)


def test_free_decoding_reads_the_trail_of_its_own_route(with_trail, route_data, synthetic, monkeypatch):
    """Trained with the trail, the model is read by free decoding with the exact trail of the route it
    writes (each patch against brute force on its own waypoints), and constrained decoding still routes."""
    from ctmap.fileio import read_jsonl
    from ctmap.routelm import load_model, predict
    from ctmap.routelm.observe import ObservingLM
    from ctmap.routing import validate_cells
    from ctmap.semantic.routetext import parse_route_text

    m, run = with_trail
    assert run["preset"]["trail"] and run["final_loss"] < run["first_loss"]
    assert load_model(m).model.trail
    seen = []
    orig = ObservingLM.forward

    def spy(self, input_ids, trail=None, **kw):
        if trail is not None:
            seen.append(trail.numpy().copy())
        return orig(self, input_ids, trail=trail, **kw)

    monkeypatch.setattr(ObservingLM, "forward", spy)
    recs = read_jsonl(route_data / "test.jsonl")[:3]
    preds = predict(recs, m, "free", twin=synthetic)
    wp = [tuple(w) for w in parse_route_text(preds[0]["text"])]
    read = [s[0] for s in seen if s.any()]  # the query and the start read an empty trail
    assert len(read) >= len(wp) - 2 >= 1
    for i in range(1, len(wp) - 1):  # the patch read before the move from waypoint i
        assert (read[i - 1] == brute_patch(wp[:i], wp[i], 10)).all(), i
    monkeypatch.setattr(ObservingLM, "forward", orig)
    for rec, p in zip(recs[:2], predict(recs[:2], m, "constrained", twin=synthetic, beam=2)):
        w = parse_route_text(p["text"])
        assert tuple(w[-1]) == tuple(rec["meta"]["end"])
        assert validate_cells(synthetic.grid(), rasterize_polyline(w)) is None
