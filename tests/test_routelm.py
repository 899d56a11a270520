"""The route language model: tokenizer, training (tiny preset), the three decoders, CLI errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from ctmap.errors import InvalidInput, InvalidQuery, NoRoute


@pytest.fixture(scope="module")
def data(route_data):
    """The synthetic twin's dataset (conftest's ``route_data``)."""
    return route_data


@pytest.fixture(scope="module")
def model(tmp_path_factory, synthetic, data):
    from ctmap.routelm import train

    m = tmp_path_factory.mktemp("routelm_m") / "M"
    run = train(synthetic, data, m, preset="tiny", progress=lambda s: None)
    return m, run


@pytest.fixture(scope="module")
def test_records(data):
    from ctmap.fileio import read_jsonl

    return read_jsonl(data / "test.jsonl")[:5]


def test_tokenizer_round_trip(synthetic, data):
    from ctmap.routelm import RouteTokenizer
    from ctmap.fileio import read_jsonl
    from ctmap.semantic.routetext import parse_route_text

    recs = read_jsonl(data / "train.jsonl")
    tok = RouteTokenizer.build(recs, synthetic.nx, synthetic.ny)
    rec = recs[0]
    ids, k = tok.encode_record(rec)
    assert ids[0] == tok.bos_id and ids[k - 1] == tok.ast_id and ids[-1] == tok.eos_id
    answer = rec["messages"][-1]["content"]
    back = tok.decode_route(ids[k:])
    assert np.array_equal(parse_route_text(back), parse_route_text(answer))
    # RSS values survive to the whole dBm; the derived offsets point at the destination
    want = [round(float(v.split(",")[2].strip(" )"))) for v in answer.split("(")[2:]]
    got = [float(v.split(",")[2].strip(" )")) for v in back.split("(")[2:]]
    assert got == want
    end = rec["meta"]["end"]
    first = [t for t in ids[k:] if tok.kind(t) in ("dx", "dy")][:2]
    start = rec["meta"]["start"]
    assert [tok.value(t) for t in first] == [end[0] - start[0], end[1] - start[1]]
    # prompt without the system message is shorter and has no [SYS]
    assert tok.sys_id not in tok.encode_prompt(rec["messages"], system=False)
    assert tok.unk_id in tok.encode_text("a zebra word")


def test_answer_is_moves_with_derived_positions(synthetic, data):
    """One move token per step; the X Y after it are where the move leads; only moves, R, EOS are learned."""
    from ctmap.routelm import RouteTokenizer
    from ctmap.routelm.batches import _collate
    from ctmap.fileio import read_jsonl
    from ctmap.semantic.routetext import parse_route_text

    recs = read_jsonl(data / "train.jsonl")
    tok = RouteTokenizer.build(recs, synthetic.nx, synthetic.ny, max_step=10)
    rec = recs[1]
    ids, k = tok.encode_record(rec)
    wp = parse_route_text(rec["messages"][-1]["content"])
    moves = [tok.move(t) for t in ids[k:] if tok.kind(t) == "m"]
    assert moves == [tuple(int(v) for v in d) for d in np.diff(wp, axis=0)]
    xs = [tok.value(t) for t in ids[k:] if tok.kind(t) == "x"]
    assert xs == list(wp[:, 0])
    lab = _collate([(ids, k)], tok.pad_id, tok.derived_ranges)["labels"]
    learned = {tok.kind(int(t)) for t in lab[0] if t >= 0}
    assert learned == {"m", "r", "s"}  # moves, RSS, [EOS]
    with pytest.raises(InvalidInput, match="longer than"):
        RouteTokenizer.build(recs, synthetic.nx, synthetic.ny, max_step=1).encode_record(rec)


def test_tokenizer_rejects_out_of_grid():
    from ctmap.routelm import RouteTokenizer

    tok = RouteTokenizer(10, 8, ["find"])
    with pytest.raises(InvalidQuery):
        tok.x_id(10)
    assert tok.encode_text("(12, 3)") == [tok.unk_id]


def test_training_lowers_loss_and_records_run(model, data):
    from ctmap.routelm.train import file_hash

    m, run = model
    assert run["final_loss"] < 0.7 * run["first_loss"]
    assert run["data_sha256"] == file_hash(data / "train.jsonl")
    for name in ("run.json", "loss.png", "loss.csv", "tokenizer.json", "model"):
        assert (m / name).exists(), name
    assert not (m / "checkpoint.pt").exists()
    assert json.loads((m / "run.json").read_text())["config_hash"] == run["config_hash"]


def test_training_again_is_a_no_op_and_other_config_is_refused(model, synthetic, data):
    from ctmap.routelm import train

    m, run = model
    again = train(synthetic, data, m, preset="tiny", progress=lambda s: None)
    assert again["config_hash"] == run["config_hash"] and again["train_seconds"] == run["train_seconds"]
    with pytest.raises(InvalidInput):
        train(synthetic, data, m, preset="tiny", seed=1, progress=lambda s: None)


def test_training_is_defined_by_steps_not_by_the_clock(model, synthetic, data, tmp_path, monkeypatch):
    """A preset trains all its steps whatever the machine's speed: on a clock that makes the run last
    twice the preset's budget (past the former 3-minute cap) the same steps give the same losses and
    the same configuration hash; the safety cap, when it fires, is recorded (capped, steps done of
    planned) and ``ctmap reproduce`` refuses such a model unless --allow-capped."""
    import importlib
    import types

    from ctmap.routelm import train
    from ctmap.routelm.model import get_preset
    from ctmap.reproduce.steps_model import check_complete

    m, run = model
    assert run["steps"] == run["steps_planned"] and not run["capped"] and not run["stopped_on_time"]
    assert "max_minutes" in get_preset("tiny").to_dict()  # the presets' hashes are what they were
    budget_s = get_preset("tiny").max_minutes * 60
    clock = {"t": 1e6, "dt": 2 * budget_s / run["steps"]}  # about one clock reading per step

    def slow_clock():
        clock["t"] += clock["dt"]
        return clock["t"]

    T = importlib.import_module("ctmap.routelm.train")  # the module (ctmap.routelm.train is also the function)
    monkeypatch.setattr(T, "time", types.SimpleNamespace(time=slow_clock))
    slow = train(synthetic, data, tmp_path / "slow", preset="tiny", progress=lambda s: None)
    monkeypatch.undo()
    assert slow["train_seconds"] > budget_s and not slow["capped"]
    assert slow["steps"] == slow["steps_planned"] == run["steps"] and slow["config_hash"] == run["config_hash"]
    assert (tmp_path / "slow" / "loss.csv").read_text() == (m / "loss.csv").read_text()
    capped = train(synthetic, data, tmp_path / "capped", preset="tiny", cap_minutes=1e-6, progress=lambda s: None)
    assert capped["capped"] and capped["steps"] < capped["steps_planned"] == run["steps_planned"]
    assert capped["config_hash"] == run["config_hash"]  # the cap is an execution setting
    assert json.loads((tmp_path / "capped" / "run.json").read_text())["capped"]
    with pytest.raises(InvalidInput, match="--allow-capped") as err:
        check_complete({"full": run, "no_system": capped}, allow_capped=False)
    assert f"stopped at step {capped['steps']} of {capped['steps_planned']}" in str(err.value)
    assert check_complete({"full": run, "no_system": capped}, allow_capped=True) == ["no_system"]
    assert check_complete({"full": run, "old": {"stopped_on_time": False}}, allow_capped=False) == []
    with pytest.raises(InvalidInput, match="time cap"):
        train(synthetic, data, tmp_path / "bad", preset="tiny", cap_minutes=0.0)


@pytest.mark.parametrize("context", ["step", "route"])
def test_constrained_routes_are_valid_by_construction(model, synthetic, test_records, context):
    """Every constrained output is a legal cell path from the start; those that end at the end score valid."""
    from ctmap.routelm import predict
    from ctmap.routing import rasterize_polyline, validate_cells
    from ctmap.semantic.routetext import parse_route_text
    from ctmap.semantic.evaluate import evaluate

    m, _ = model
    preds = predict(test_records, m, "constrained", twin=synthetic, beam=1, context=context)
    for rec, p in zip(test_records, preds):
        wp = parse_route_text(p["text"])
        assert tuple(wp[0]) == tuple(rec["meta"]["start"])
        cells = rasterize_polyline(wp)
        assert validate_cells(synthetic.grid(), cells) is None
        seg = np.hypot(*np.diff(wp, axis=0).T)
        assert seg.max(initial=0) <= rec["meta"]["waypoint_spacing_m"] + 1e-9
    res = evaluate(synthetic, test_records, preds)
    fails = {k: v for k, v in res["failures"]["model"].items() if v}
    assert set(fails) <= {"wrong_endpoints"}  # the only way to fail: the search gave up before the end


def test_constrained_decoding_reads_the_ends_from_the_query_without_meta(model, synthetic, test_records):
    """A plain chat record (no ``meta``) is decoded from the ends its user message names: the same
    route as with the record's meta, from its start."""
    from ctmap.routelm import predict
    from ctmap.semantic.routetext import parse_route_text

    m, _ = model
    recs = test_records[:2]
    bare = [{"id": r["id"], "messages": r["messages"]} for r in recs]
    with_meta = predict(recs, m, "constrained", twin=synthetic, beam=2)
    without = predict(bare, m, "constrained", twin=synthetic, beam=2)
    assert [p["text"] for p in without] == [p["text"] for p in with_meta]
    assert [tuple(parse_route_text(p["text"])[0]) for p in without] == [tuple(r["meta"]["start"]) for r in recs]


def test_waypoint_mode_is_always_valid(model, synthetic, test_records):
    from ctmap.routelm import predict
    from ctmap.semantic.evaluate import evaluate

    m, _ = model
    preds = predict(test_records, m, "waypoints", twin=synthetic)
    row = evaluate(synthetic, test_records, preds)["rows"][0]
    assert row["success"] == 100.0


@pytest.mark.parametrize("context", ["step", "route"])
def test_free_mode_text_is_parseable_route_text(model, synthetic, test_records, context):
    from ctmap.routelm import predict
    from ctmap.semantic.routetext import parse_route_text

    m, _ = model
    preds = predict(test_records[:2], m, "free", twin=synthetic, context=context)
    for rec, p in zip(test_records, preds):
        assert p["text"].startswith("Route (x, y")
        assert tuple(parse_route_text(p["text"])[0]) == tuple(rec["meta"]["start"])


def test_unknown_context_is_a_clear_error(model, synthetic, test_records):
    from ctmap.routelm import predict

    m, _ = model
    with pytest.raises(InvalidQuery, match="context"):
        predict(test_records[:1], m, "constrained", twin=synthetic, context="history")
    with pytest.raises(InvalidQuery, match="observe the twin, need the twin"):
        predict(test_records[:1], m, "free")  # trained on a Twin object: no directory to load it from


def test_remove_loops_cuts_cycles():
    from ctmap.routelm.decode import remove_loops

    path = [(0, 0), (1, 0), (2, 0), (2, 1), (1, 0), (1, 1), (2, 2)]
    assert remove_loops(path).tolist() == [[0, 0], [1, 0], [1, 1], [2, 2]]


def test_generate_route_returns_cells(model, synthetic, test_records):
    from ctmap.routelm import generate_route

    m, _ = model
    rec = test_records[0]
    cells = generate_route(m, synthetic, tuple(rec["meta"]["start"]), tuple(rec["meta"]["end"]),
                           decoding="waypoints")
    assert cells[0] == tuple(rec["meta"]["start"]) and cells[-1] == tuple(rec["meta"]["end"])
    # constrained, from a Markov model: its most likely route (the A* search)
    from ctmap.routelm import predict
    from ctmap.semantic.routetext import route_text_cells

    cells = generate_route(m, synthetic, tuple(rec["meta"]["start"]), tuple(rec["meta"]["end"]), time_limit_s=None)
    rec = {**rec, "meta": {**rec["meta"], "objective": "inverse-signal"}}
    want = route_text_cells(predict([rec], m, "constrained", twin=synthetic, search="astar")[0]["text"])
    assert cells == [tuple(map(int, c)) for c in want]


def test_cli_errors_are_one_line(tmp_path, data):
    from typer.testing import CliRunner

    from ctmap.interfaces.cli import app

    r = CliRunner().invoke(app, ["train", str(tmp_path / "nowhere"), str(data), "--out", str(tmp_path / "M")])
    assert r.exit_code == 2 and "InvalidTwin" in r.output
    r = CliRunner().invoke(app, ["predict", str(data / "test.jsonl"), "--model", str(tmp_path / "none"),
                                 "--out", str(tmp_path / "P.jsonl")])
    assert r.exit_code == 2 and "InvalidInput" in r.output
    assert not (tmp_path / "P.jsonl").exists()
    r = CliRunner().invoke(app, ["train", str(tmp_path / "nowhere"), str(data), "--out", str(tmp_path / "M"),
                                 "--cap-minutes", "-1"])
    assert r.exit_code == 2 and "--cap-minutes" in r.output and len(r.output.strip().splitlines()) == 1


def test_base_model_without_weights_is_a_clear_error(tmp_path, synthetic, data):
    from ctmap.routelm import train

    (tmp_path / "base").mkdir()
    with pytest.raises(InvalidInput, match="no pretrained checkpoint"):
        train(synthetic, data, tmp_path / "M", base_model=tmp_path / "base", progress=lambda s: None)


def test_cli_predict_writes_predictions(model, data, tmp_path, synthetic):
    from typer.testing import CliRunner

    from ctmap.interfaces.cli import app

    twin_dir = tmp_path / "twin"
    synthetic.save(twin_dir)
    m, _ = model
    small = tmp_path / "q.jsonl"
    small.write_text("".join(line for line in (data / "test.jsonl").read_text().splitlines(True)[:2]))
    out = tmp_path / "P.jsonl"
    r = CliRunner().invoke(app, ["predict", str(small), "--model", str(m), "--out", str(out), "--decoding",
                                 "waypoints", "--twin", str(twin_dir)])
    assert r.exit_code == 0, r.output
    lines = [json.loads(x) for x in out.read_text().splitlines()]
    assert len(lines) == 2 and all(set(x) == {"id", "text"} for x in lines)
    for bad, says in ((["--samples", "2"], "constrained decoding only"),
                      (["--samples", "2", "--decoding", "constrained", "--temperature", "0"], "temperature")):
        out2 = tmp_path / "P2.jsonl"
        r = CliRunner().invoke(app, ["predict", str(small), "--model", str(m), "--out", str(out2),
                                     "--twin", str(twin_dir), "--decoding", "waypoints", *bad])
        assert r.exit_code == 2 and says in r.output and "Traceback" not in r.output, r.output
        assert not out2.exists()


def test_recovery_examples_are_open_answers_without_eos(synthetic, data, monkeypatch):
    """Recovery examples (preset ``recover``) are added per record; a cut answer is trained without [EOS]."""
    import dataclasses
    import importlib

    from ctmap.fileio import read_jsonl
    from ctmap.routelm.model import get_preset
    from ctmap.routelm.targets import recovery_routes
    from ctmap.routelm.tokenizer import RouteTokenizer

    tr = importlib.import_module("ctmap.routelm.train")  # the module (the package exports the function)
    grid = synthetic.grid()
    records = read_jsonl(data / "train.jsonl")[:6]
    plain = tr._task_examples(records, grid, get_preset("tiny"), np.random.default_rng(0), augment=True)
    # a short horizon, so that most recoveries on this small twin are cut
    monkeypatch.setattr(tr, "recovery_routes", lambda *a, **kw: recovery_routes(*a, **kw, horizon=12))
    preset = dataclasses.replace(get_preset("tiny"), recover=4)
    ex = tr._task_examples(records, grid, preset, np.random.default_rng(0), augment=True)
    assert len(ex) == len(plain) + 4 * len(records)
    assert not any(e["open"] for e in plain) and sum(e["open"] for e in ex) >= 2 * len(records)
    tok = RouteTokenizer.build(records, grid.shape[1], grid.shape[0], max_step=10)
    for e in ex:
        ids, _ = tr._encode_example(tok, e)
        assert (ids[-1] == tok.eos_id) == (not e["open"])
        assert (e["route"] is None) == e["open"]


def test_cell_features_match_a_walk_along_each_direction():
    """The vectorised observations equal a cell-by-cell walk (brute force) on a random small map."""
    from ctmap.routelm.observe import DIRECTIONS, DISTANCES, N_FEATURES, SCALES, cell_features
    from ctmap.routing.objectives import INVERSE_EPS, inverse_signal_costs

    rng = np.random.default_rng(3)
    walk = rng.random((23, 31)) > 0.3
    rss = rng.uniform(-120, -40, walk.shape)
    feats = cell_features(walk, rss, standardise=False)
    assert feats.shape == (23, 31, N_FEATURES)
    cost = inverse_signal_costs(rss, walk) * INVERSE_EPS
    for y, x in [(0, 0), (11, 15), (22, 30), (5, 27)] + [tuple(rng.integers((23, 31))) for _ in range(6)]:
        want = []
        for dx, dy in DIRECTIONS:
            vals, free, run = [], True, 0
            for s in range(1, DISTANCES[-1] + 1):
                cx, cy = x + s * dx, y + s * dy
                free = free and 0 <= cx < 31 and 0 <= cy < 23 and bool(walk[cy, cx])
                run += free
                vals.append(cost[cy, cx] if free else 1.0)
            want += [np.mean(vals[:d]) for d in DISTANCES] + [run / DISTANCES[-1]]
        for side in SCALES:
            for dx, dy in ((0, 0),) + DIRECTIONS:
                cx, cy = x + dx * side - side // 2, y + dy * side - side // 2
                xs, ys = slice(max(cx, 0), max(cx + side, 0)), slice(max(cy, 0), max(cy + side, 0))
                block_w, block_c = walk[ys, xs], cost[ys, xs]
                want.append(block_c[block_w].mean() if block_w.any() else 1.0)
        want.append(cost[y, x] if walk[y, x] else 1.0)
        assert np.allclose(feats[y, x], want, atol=1e-5), (y, x)
    std = cell_features(walk, rss)
    assert np.allclose(std[walk].mean(axis=0), 0, atol=1e-4)


def test_observing_model_reads_the_twin_at_waypoints(model, synthetic, test_records):
    """The model's next-move distribution depends on the observation of the waypoint it stands on
    (and only through X Y pairs); a changed signal map reaches the model through ``see``."""
    import torch

    from ctmap.routelm import load_model

    m, run = model
    assert run["observe"]
    rm = load_model(m)
    rm.see(synthetic)
    rec = test_records[0]
    ids, k = rm.tok.encode_record(rec)
    x = torch.tensor([ids[:k + 6]])
    with torch.no_grad():
        before = rm.model(input_ids=x).logits[0, -1].numpy()
        saved = rm.model.feats.clone()
        rm.model.feats = torch.zeros_like(saved)
        blind = rm.model(input_ids=x).logits[0, -1].numpy()
        words = torch.tensor([rm.tok.encode_text("find a route")])
        a = rm.model(input_ids=words).logits.numpy()
        rm.model.feats = saved
        b = rm.model(input_ids=words).logits.numpy()
    assert not np.allclose(before, blind, atol=1e-4)
    assert np.array_equal(a, b)  # no coordinates, nothing observed
    from ctmap.twin.updates import apply_event

    live = synthetic.copy()
    rm.see(live)
    assert torch.equal(rm.model.feats, saved)
    apply_event(live, {"type": "disable_bs", "bs": live.base_stations[0].name})
    rm.see(live)  # the live update changed the signal map: the model sees the new one
    assert rm.seen is live.rss_dbm and not torch.equal(rm.model.feats, saved)
    rm.see(synthetic)


@pytest.mark.parametrize("in_place", [False, True])
def test_incremental_components_equal_a_full_labelling(in_place):
    """After every move, the constraint state's components are those of a fresh labelling of the free
    cells, whether the labels were kept, pockets the route closed off relabelled, or all labelled
    afresh; in place, a refused move leaves the state's grids as they were."""
    from scipy import ndimage

    from ctmap.routelm.decode import RouteConstraints

    rng = np.random.default_rng(5)
    splits = moves_made = refused = pockets = 0
    for trial in range(6):
        walk = rng.random((40, 40)) > 0.25
        walk[20, :] = walk[:, 20] = True
        cons = RouteConstraints(walk, (20, 39), max_segment=6)
        st = cons.start((20, 0))
        full_labels = cons._labels
        cons.relabels = 0

        def counted(visited, cons=cons, full_labels=full_labels):
            cons.relabels += 1
            return full_labels(visited)

        cons._labels = counted
        for _ in range(40):
            moves = [(st.pos[0] + dx, st.pos[1] + dy) for dx, dy in rng.integers(-4, 5, (30, 2))]
            nxt = None
            for w in moves:
                cells = cons.segment(st, w)
                if cells is None or w == cons.end:
                    continue
                before = st.visited.copy(), st.labels.copy()
                if (nxt := cons.advance(st, w, cells, in_place)) is not None:
                    break
                refused += 1
                assert np.array_equal(st.visited, before[0]) and np.array_equal(st.labels, before[1])
            if nxt is None:
                break
            full = ndimage.label(walk & ~nxt.visited, structure=ndimage.generate_binary_structure(2, 1))[0]
            free = full > 0
            assert np.array_equal(nxt.labels > 0, free)
            pairs = set(zip(full[free].tolist(), nxt.labels[free].tolist()))
            assert len(pairs) == len(np.unique(full[free])) == len(np.unique(nxt.labels[free]))
            st = nxt
            moves_made += 1
        splits += cons.relabels
        pockets += cons._fresh - walk.size
    assert 0 < splits < moves_made  # mostly the labels are kept; some moves took the full relabelling
    assert pockets > 0  # and some closed pockets off
    assert refused > 0  # some moves cut the end off and were refused


def test_model_of_other_observations_is_refused(model, tmp_path):
    import shutil

    from ctmap.routelm import load_model

    m, _ = model
    old = tmp_path / "M_old"
    shutil.copytree(m, old)
    run = json.loads((old / "run.json").read_text())
    (old / "run.json").write_text(json.dumps({**run, "observe_version": 1}))
    with pytest.raises(InvalidInput, match="observations of version 1.*train the model again"):
        load_model(old)


MOVE_FLAGS = {"sight": True, "move_features": True, "previous": True}


def _wake_move_scores(model):
    """An untrained model with move features starts without their term: give it one to compare."""
    import torch

    if getattr(model, "move_features", False):
        with torch.no_grad():
            model.move_query.weight.normal_(0.0, 0.5)


@pytest.mark.parametrize("flags", [{}, MOVE_FLAGS], ids=["plain", "move-features"])
def test_markov_attention_equals_reading_each_waypoint_alone(synthetic, data, flags):
    """Trained with Markov attention, the model's outputs at every waypoint of a whole answer are
    those of the query followed by that waypoint alone: what the decoder reads in context step."""
    import dataclasses

    import torch

    from ctmap.routelm import RouteTokenizer, build_model
    from ctmap.routelm.decode import RouteModel, _Reader
    from ctmap.routelm.model import PRESETS
    from ctmap.routelm.observe import cell_features
    from ctmap.routelm.batches import _collate
    from ctmap.fileio import read_jsonl

    recs = read_jsonl(data / "train.jsonl")
    tok = RouteTokenizer.build(recs, synthetic.nx, synthetic.ny)
    preset = dataclasses.replace(PRESETS["tiny"], markov=True, **flags)
    model = build_model(tok, preset, n_positions=2048, seed=1,
                        features=(cell_features(synthetic.walkable, synthetic.rss_dbm), synthetic.walkable)).eval()
    _wake_move_scores(model)
    seqs = [tok.encode_record(r) for r in recs[:3]]
    batch = _collate(seqs, tok.pad_id, tok.derived_ranges, tok.waypoint_start)
    with torch.no_grad():
        full = torch.log_softmax(model(**batch).logits, dim=-1).numpy()
    rm = RouteModel(model, tok, {"preset": preset.to_dict()}, None)
    for b, (ids, k) in enumerate(seqs):
        reader = _Reader(rm, ids[:k], prompt_at=lambda pos: [])
        assert reader.markov
        moves = [i for i in range(k, len(ids)) if tok.kind(ids[i]) == "m"][:5]
        assert len(moves) >= 3
        for g, (a, z) in enumerate(zip([k] + moves, moves)):  # the header + first waypoint, then M X Y DX DY R
            lp = reader.begin(ids[a:z])[1] if g == 0 else reader.after(None, ids[a:z], None)
            assert np.allclose(lp, full[b, z - 1], atol=1e-4), (b, g)  # the next move's distribution
        groups = [ids[a:z] for a, z in zip(moves, moves[1:])]  # a beam's waypoints, read in one batch
        many = reader.after_many([(None, grp, None) for grp in groups])
        assert len(many) == len(groups) >= 2
        assert all(np.allclose(m, reader.after(None, grp, None), atol=1e-5) for m, grp in zip(many, groups))
        causal = _collate(seqs[:1], tok.pad_id, tok.derived_ranges)
        with torch.no_grad():  # the ordinary causal reading differs after the first waypoint
            plain = torch.log_softmax(model(**causal).logits, dim=-1).numpy()
        m0 = [i for i in range(seqs[0][1], len(seqs[0][0])) if tok.kind(seqs[0][0][i]) == "m"]
        assert not np.allclose(plain[0, m0[2] - 1], full[0, m0[2] - 1], atol=1e-4)


@pytest.mark.parametrize("flags", [{}, MOVE_FLAGS], ids=["plain", "move-features"])
def test_packed_markov_loss_equals_the_masked_answers(synthetic, data, flags):
    """Training packs Markov attention (shared part once, waypoints as a batch of short sequences):
    its loss and gradients are those of the whole answers read under the Markov mask, open answers
    (no [EOS]) and answers of different lengths in one batch included."""
    import dataclasses

    import torch

    from ctmap.routelm import RouteTokenizer, build_model
    from ctmap.routelm.model import PRESETS, markov_loss
    from ctmap.routelm.observe import cell_features
    from ctmap.routelm.batches import _collate, pack_markov
    from ctmap.fileio import read_jsonl

    recs = read_jsonl(data / "train.jsonl")
    tok = RouteTokenizer.build(recs, synthetic.nx, synthetic.ny)
    preset = dataclasses.replace(PRESETS["tiny"], markov=True, **flags)
    model = build_model(tok, preset, n_positions=2048, seed=3,
                        features=(cell_features(synthetic.walkable, synthetic.rss_dbm), synthetic.walkable))
    _wake_move_scores(model)
    seqs = [tok.encode_record(r) for r in recs[:4]]
    seqs[1] = (seqs[1][0][:-1], seqs[1][1])  # an open answer: cut before its [EOS]
    assert len({len(s) for s, _ in seqs}) > 1

    def loss_and_grad(f):
        model.zero_grad()
        loss = f()
        loss.backward()
        return float(loss.detach()), model.lm.transformer.h[0].attn.c_attn.weight.grad.clone()

    masked = loss_and_grad(lambda: model(**_collate(seqs, tok.pad_id, tok.derived_ranges, tok.waypoint_start)).loss)
    packed = loss_and_grad(lambda: markov_loss(model, pack_markov(seqs, tok.pad_id, tok.derived_ranges,
                                                                  tok.waypoint_start)))
    causal = loss_and_grad(lambda: model(**_collate(seqs, tok.pad_id, tok.derived_ranges)).loss)
    assert packed[0] == pytest.approx(masked[0], rel=1e-5)
    assert torch.allclose(packed[1], masked[1], atol=1e-6, rtol=1e-4)
    assert causal[0] != pytest.approx(masked[0], rel=1e-3)  # the comparison can tell readings apart
    with pytest.raises(ValueError, match="first token carries a label"):  # X tokens must stay derived
        pack_markov(seqs, tok.pad_id, [(tok.dx0, tok.m0)], tok.waypoint_start)


def test_a_segment_may_not_pass_over_the_destination():
    """A route that crossed its destination could never end on it (no cell twice): such a segment is
    refused, the one onto the destination is allowed, and so is a parallel one beside it."""
    from ctmap.routelm.decode import RouteConstraints

    cons = RouteConstraints(np.ones((20, 20), bool), end=(5, 7), max_segment=5.0)
    st = cons.start((5, 5))
    assert cons.segment(st, (5, 9)) is None
    assert cons.segment(st, (5, 7)) is not None
    assert cons.segment(st, (6, 9)) is not None


def _decode_args(m, synthetic, rec):
    from ctmap.routelm import load_model
    from ctmap.routelm.decode import _prompt_from

    rm = load_model(m)
    rm.see(synthetic)
    msgs = rec["messages"]
    start, end = tuple(rec["meta"]["start"]), tuple(rec["meta"]["end"])
    prompt = rm.tok.encode_prompt(msgs)
    return (rm, prompt, synthetic.walkable, synthetic.rss_dbm, start, end), _prompt_from(rm, msgs, end, True)


def test_sampled_routes_are_valid_and_drawn_from_the_model(model, synthetic, test_records):
    """Draws are valid by construction (the harness passes each). Near temperature 0 every draw
    takes the model's likeliest valid move, so the draws agree, and one that finishes is the greedy
    route (which then never had to back up); at temperature 1 they differ."""
    from ctmap.routelm.decode import decode_constrained, sample_constrained
    from ctmap.semantic.routetext import check_route_text

    m, _ = model
    n_cold, distinct_hot = 0, []
    for rec in test_records:
        args, prompt_at = _decode_args(m, synthetic, rec)
        tok = args[0].tok
        cold = sample_constrained(*args, 4, temperature=1e-6, seed=1, prompt_at=prompt_at)
        hot = sample_constrained(*args, 8, temperature=1.0, seed=1, prompt_at=prompt_at)
        for ids in cold + hot:
            cells, reason = check_route_text(synthetic.grid(), tok.decode_route(ids), args[4], args[5])
            assert reason is None, reason
        if cold:
            n_cold += 1
            assert all(ids == cold[0] for ids in cold)
            assert cold[0] == decode_constrained(*args, beam=1, prompt_at=prompt_at)[0]
        distinct_hot.append(len({tuple(ids) for ids in hot}))
    assert n_cold >= 1 and max(distinct_hot) >= 2
    with pytest.raises(InvalidQuery, match="temperature"):
        sample_constrained(*args, 2, temperature=0.0, prompt_at=prompt_at)


def test_best_of_the_draws_costs_no_more_than_the_beam(model, synthetic, test_records):
    """With draws, constrained decoding returns the cheapest candidate under the query's objective:
    never dearer than the beam's own route; ``cheapest_route`` skips invalid text and, checked
    against ``path_cost`` directly, picks the least ``J``."""
    from ctmap.routelm import predict
    from ctmap.routelm.decode import cheapest_route
    from ctmap.routing import path_cost
    from ctmap.semantic.routetext import check_route_text, route_text_cells

    m, _ = model
    grid = synthetic.grid()
    beam = predict(test_records, m, "constrained", twin=synthetic, beam=2)
    best = predict(test_records, m, "constrained", twin=synthetic, beam=2, samples=6)

    def j(rec, text):  # None for a route the harness refuses (an unfinished one)
        if check_route_text(grid, text, rec["meta"]["start"], rec["meta"]["end"])[1] is not None:
            return None
        return path_cost(grid, route_text_cells(text), rec["meta"]["objective"])

    n_valid = 0
    for rec, b, s in zip(test_records, beam, best):
        if j(rec, b["text"]) is not None:
            n_valid += 1
            assert j(rec, s["text"]) <= j(rec, b["text"]) + 1e-9
    assert n_valid >= 1
    rec, two = next((r, (b["text"], s["text"])) for r, b, s in zip(test_records, beam, best)
                    if j(r, b["text"]) is not None and b["text"] != s["text"])
    texts = [*two, "not a route"]
    start, end = rec["meta"]["start"], rec["meta"]["end"]
    pick = cheapest_route(grid, texts, start, end, rec)
    assert pick == min(two, key=lambda t: j(rec, t))
    assert cheapest_route(grid, texts[::-1], start, end, rec) == pick


def _box_query(m, synthetic, start, end, margin=5):
    """A query of the tiny model on the synthetic twin with the walkable cells cut to a box around
    its ends (small enough for a brute-force reference)."""
    from ctmap.routelm import load_model
    from ctmap.routelm.decode import _prompt_from
    from ctmap.semantic.routetext import SYSTEM_PROMPT, user_query

    rm = load_model(m)
    rm.see(synthetic)
    msgs = [{"role": "system", "content": SYSTEM_PROMPT}, {"role": "user", "content": user_query(start, end)}]
    walk = np.zeros_like(synthetic.walkable)
    (x0, y0), (x1, y1) = np.minimum(start, end) - margin, np.maximum(start, end) + margin + 1
    walk[y0:y1, x0:x1] = synthetic.walkable[y0:y1, x0:x1]
    return (rm, rm.tok.encode_prompt(msgs), walk, synthetic.rss_dbm, start, end), _prompt_from(rm, msgs, end, True)


def test_astar_finds_the_models_most_likely_route(model, synthetic):
    """The exact pass returns the route of least summed -log p(move | waypoint): checked against
    scipy's Dijkstra on the explicit graph (every cell read by the model, every legal move from
    RouteConstraints.segment); the default greedy-then-exact passes give the same route; a spent
    deadline gives an unfinished route."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    from ctmap.routelm.decode import RouteConstraints, _search_root, decode_most_likely, read_cells
    from ctmap.semantic.routetext import check_route_text, parse_route_text

    m, _ = model
    free = np.argwhere(synthetic.walkable[20:70, 20:100]) + [20, 20]
    rng = np.random.default_rng(3)
    checked = 0
    while checked < 3:
        (sy, sx), (ey, ex) = free[rng.integers(len(free), size=2)]
        start, end = (int(sx), int(sy)), (int(ex), int(ey))
        if not 8 <= np.hypot(sx - ex, sy - ey) <= 16:
            continue
        args, prompt_at = _box_query(m, synthetic, start, end)
        rm, walk = args[0], args[2]
        try:
            sr = _search_root(*args, prompt_at=prompt_at)
        except NoRoute:  # ends not joined inside the box
            continue
        tok = rm.tok
        ids, reached = decode_most_likely(*args, prompt_at=prompt_at, passes=(0.0,))
        text = tok.decode_route(ids)
        assert reached and check_route_text(synthetic.grid(), text, start, end)[1] is None
        # the reference: the model's move log-probabilities at every free cell of the box
        cells = [tuple(map(int, c)) for c in np.argwhere(walk)[:, ::-1]]
        lps = read_cells(rm, sr, cells, args[3])
        index = {c: i for i, c in enumerate(cells)}
        cons = RouteConstraints(walk, end, sr.cons.max_segment)
        st = cons.start(start)
        st.visited[:] = False  # no cell used: every legal move of the graph
        st.labels = cons._labels(st.visited)
        rows, cols, w = [], [], []
        for c in cells:
            st.pos = c
            for mi, (dx, dy) in enumerate(tok.moves):
                q = (c[0] + int(dx), c[1] + int(dy))
                if q != c and q in index and c != end and cons.segment(st, q) is not None:
                    rows.append(index[c])
                    cols.append(index[q])
                    w.append(-float(lps[index[c]][mi]) + 1e-12)  # sparse graphs drop zero weights
        graph = sp.csr_matrix((w, (rows, cols)), shape=(len(cells), len(cells)))
        best = dijkstra(graph, indices=index[start])[index[end]]
        wp = [tuple(map(int, p)) for p in parse_route_text(text)]
        got = sum(-float(lps[index[a]][tok.moves.tolist().index([b[0] - a[0], b[1] - a[1]])])
                  for a, b in zip(wp[:-1], wp[1:]))
        assert got == pytest.approx(best, abs=1e-4)
        assert decode_most_likely(*args, prompt_at=prompt_at)[0] == ids  # greedy pass, then the exact one
        late, reached = decode_most_likely(*args, prompt_at=prompt_at, deadline=0.0)
        assert not reached and check_route_text(synthetic.grid(), tok.decode_route(late), start, end)[1] == "wrong_endpoints"
        checked += 1


def test_astar_search_through_predict(model, synthetic, test_records):
    """``search="astar"`` answers valid routes through the same harness; an unknown search and a
    model read in context route (not Markov) are clear errors."""
    from ctmap.routelm import predict
    from ctmap.semantic.evaluate import evaluate

    m, _ = model
    preds = predict(test_records, m, "constrained", twin=synthetic, search="astar")
    res = evaluate(synthetic, test_records, preds)
    assert res["rows"][0]["success"] == 100.0
    with pytest.raises(InvalidQuery, match="unknown search"):
        predict(test_records[:1], m, "constrained", twin=synthetic, search="dfs")
    with pytest.raises(InvalidQuery, match="Markov"):
        predict(test_records[:1], m, "constrained", twin=synthetic, search="astar", context="route")


def test_astar_predictions_say_which_pass_answered_and_rows_their_exact_share(model, synthetic, test_records):
    """Each A* prediction names the pass that answered (the exact pass, weight 0, is the model's most
    likely route; a greedy pass with a straight-line weight is not admissible) and the harness gives
    the row its exact share: 1.0 with the greedy passes disabled, 0.0 when only a greedy pass runs,
    0.0 (all unfinished) when the cap leaves no time; a beam row has none."""
    from ctmap.routelm import predict
    from ctmap.routelm.decode.astar import _answered
    from ctmap.semantic.evaluate import evaluate

    m, _ = model
    recs = test_records[:3]
    exact = predict(recs, m, "constrained", twin=synthetic, search="astar", passes=(0.0,), time_limit_s=None)
    assert [(p["astar_pass"], p["astar_weight"]) for p in exact] == [("exact", 0.0)] * 3
    greedy = predict(recs, m, "constrained", twin=synthetic, search="astar", passes=(0.2,), time_limit_s=None)
    assert [(p["astar_pass"], p["astar_weight"]) for p in greedy] == [("greedy", 0.2)] * 3
    late = predict(recs, m, "constrained", twin=synthetic, search="astar", time_limit_s=1e-9)
    assert [(p["astar_pass"], p["astar_weight"]) for p in late] == [("unfinished", None)] * 3
    beam = predict(recs, m, "constrained", twin=synthetic, beam=2)
    res = evaluate(synthetic, recs, {"exact": exact, "greedy": greedy, "late": late, "beam": beam})
    rows = {r["model"]: r for r in res["rows"]}
    assert rows["exact"]["exact_share"] == 1.0 and rows["exact"]["astar_answers"] == {"exact": 3, "greedy": 0, "unfinished": 0}
    assert rows["greedy"]["exact_share"] == 0.0 and rows["greedy"]["astar_answers"]["greedy"] == 3
    assert rows["greedy"]["success"] == 100.0  # a greedy pass still reaches the destination
    assert rows["late"]["exact_share"] == 0.0 and rows["late"]["astar_answers"]["unfinished"] == 3
    assert "exact_share" not in rows["beam"] and "astar_pass" not in beam[0]
    # default passes (greedy first): the exact pass answers whenever it finishes, as it does here uncapped
    default = predict(recs, m, "constrained", twin=synthetic, search="astar", time_limit_s=None)
    assert [p["text"] for p in default] == [p["text"] for p in exact]
    assert all(p["astar_pass"] == "exact" for p in default)
    assert _answered(0.05, True) == {"astar_pass": "greedy", "astar_weight": 0.05}
    assert _answered(0.0, False)["astar_pass"] == "unfinished"


def test_draws_only_row_is_never_better_than_the_search_and_the_same_draws(model, synthetic, test_records):
    """``search="draws"`` answers with the cheapest of the draws alone (the peer row of 'A* + draws',
    both chosen by the scoring objective J): uncapped, both rows hold the same draws, so per query
    the row with the A* route too never costs more; every draws-only answer is a draw."""
    from ctmap.routelm import predict
    from ctmap.semantic.evaluate import evaluate
    from ctmap.semantic.routetext import check_route_text, record_cost

    m, _ = model
    grid = synthetic.grid()
    both = predict(test_records, m, "constrained", twin=synthetic, search="astar", samples=4, time_limit_s=None)
    draws = predict(test_records, m, "constrained", twin=synthetic, search="draws", samples=4, time_limit_s=None)
    assert all(p["answer"] == "draw" and "astar_pass" not in p for p in draws)
    assert all(p["answer"] in ("search", "draw") and p["astar_pass"] == "exact" for p in both)

    def cost(rec, text):
        cells, _ = check_route_text(grid, text, rec["meta"]["start"], rec["meta"]["end"],
                                    max_segment_m=rec["meta"].get("waypoint_spacing_m"))
        return np.inf if cells is None else record_cost(grid, cells, rec)

    for rec, a, d in zip(test_records, both, draws):
        assert cost(rec, a["text"]) <= cost(rec, d["text"]) + 1e-9, rec["id"]
    rows = {r["model"]: r for r in evaluate(synthetic, test_records, {"both": both, "draws": draws})["rows"]}
    assert rows["draws"]["coverage"] <= rows["both"]["coverage"] + 1e-9
    assert "exact_share" not in rows["draws"] and rows["both"]["exact_share"] == 1.0


def test_queries_that_reach_the_time_cap_are_flagged_and_counted(model, synthetic, test_records):
    """Every decoder has a default per-query cap; a query that runs until it is flagged in its
    prediction and counted by the harness beside the failure reasons."""
    from ctmap.routelm import predict
    from ctmap.routelm.decode.options import DEFAULT_TIME_LIMIT_S, DecodeOptions
    from ctmap.semantic.evaluate import evaluate

    assert DecodeOptions().time_limit_s == DEFAULT_TIME_LIMIT_S > 0
    m, _ = model
    lines = []
    preds = predict(test_records[:3], m, "constrained", twin=synthetic, beam=2, time_limit_s=1e-9,
                    progress=lines.append)
    assert [p.get("capped") for p in preds] == [True] * 3
    assert "3 stopped at the 1e-09 s cap" in lines[-1]
    res = evaluate(synthetic, test_records[:3], preds)
    assert res["failures"]["model"]["capped"] == res["rows"][0]["capped"] == 3
    ok = predict(test_records[:2], m, "constrained", twin=synthetic, beam=2)
    assert not any(p.get("capped") for p in ok)  # the default cap is far above a tiny model's decoding
    assert "capped" not in evaluate(synthetic, test_records[:2], ok)["failures"]["model"]
    with pytest.raises(InvalidQuery, match="time limit"):
        DecodeOptions(time_limit_s=-1.0)


def test_decode_options_are_checked_when_made_and_frozen():
    """The options of decoding: one frozen record, checked once (the messages of the keyword API),
    naming the strategy that decodes; the run file is read into a typed record."""
    import dataclasses

    from ctmap.routelm.decode import ASTAR_PASSES, STRATEGIES, DecodeOptions, TrainingRun

    o = DecodeOptions()
    assert (o.decoding, o.beam, o.search, o.context, o.passes, o.strategy) == (
        "constrained", 4, "beam", "step", ASTAR_PASSES, "beam")
    assert DecodeOptions("constrained", search="astar").strategy == "astar"
    assert DecodeOptions("waypoints").strategy == "waypoints" and DecodeOptions("free").strategy == "free"
    assert set(STRATEGIES) == {"free", "waypoints", "beam", "astar", "draws"}
    with pytest.raises(dataclasses.FrozenInstanceError):
        o.beam = 2
    for kw, msg in (({"decoding": "x"}, "unknown decoding"), ({"context": "y"}, "unknown context"),
                    ({"search": "z"}, "unknown search"), ({"samples": -1}, "draws are a count"),
                    ({"decoding": "free", "samples": 2}, "constrained decoding only"),
                    ({"samples": 1, "temperature": 0}, "temperature must be positive"),
                    ({"search": "draws"}, "samples of 1 or more")):
        with pytest.raises(InvalidQuery, match=msg):
            DecodeOptions(**kw)
    run = TrainingRun.from_dict({"preset": {"markov": True}, "max_segment": 7.5, "n_params": 10})
    assert run.preset["markov"] and run.max_segment == 7.5 and run.detour == 4.0 and run.answer_rss
    assert run.raw["n_params"] == 10 and not run.observe and run.max_tokens is None


@pytest.mark.parametrize("context", ["step", "route"])
def test_free_decoding_stops_on_a_repeated_waypoint_with_the_same_verdict(model, synthetic, data, context, monkeypatch):
    """Free decoding ends an answer at the first waypoint it revisits: the answer is the prefix of the
    one that runs on to its budget, and the harness's verdict (valid or not, J) is the same."""
    from ctmap.fileio import read_jsonl
    from ctmap.routelm import predict
    from ctmap.routelm.decode import free as free_mod
    from ctmap.semantic.evaluate import evaluate
    from ctmap.semantic.routetext import parse_route_text

    m, _ = model
    recs = read_jsonl(data / "test.jsonl")[:12]
    stopped = predict(recs, m, "free", twin=synthetic, context=context)
    orig = free_mod.decode_free
    monkeypatch.setattr(free_mod, "decode_free", lambda *a, **k: orig(*a, **{**k, "stop_on_repeat": False}))
    full = predict(recs, m, "free", twin=synthetic, context=context)
    cut = 0
    for a, b in zip(stopped, full):
        wa, wb = [tuple(w) for w in parse_route_text(a["text"])], [tuple(w) for w in parse_route_text(b["text"])]
        assert wa == wb[:len(wa)]
        if len(wa) < len(wb):
            cut += 1
            assert wa[-1] in wa[:-1]  # it stopped on a waypoint it had been on
        else:
            assert len(set(wa)) == len(wa)
    rows = [evaluate(synthetic, recs, p)["rows"][0] for p in (stopped, full)]
    for key in ("success", "coverage", "optimality", "edit_distance"):
        assert rows[0][key] == rows[1][key], key
    per = [{q["id"]: q["valid"] for q in evaluate(synthetic, recs, p, details=True)["queries"]} for p in (stopped, full)]
    assert per[0] == per[1]


def test_free_decoding_stops_a_walker_going_round_in_a_square(model, synthetic, data, monkeypatch):
    """A scripted walker (east, south, west, north, again) in place of the model's reader: the answer
    ends on its first revisit, where running on fills the budget; both are invalid, for the same reason."""
    from ctmap.fileio import read_jsonl
    from ctmap.routelm import load_model, predict
    from ctmap.routelm.decode import free as free_mod
    from ctmap.semantic.evaluate import evaluate
    from ctmap.semantic.routetext import parse_route_text

    m, _ = model
    tok = load_model(m).tok
    square = [tok.m_id(1, 0), tok.m_id(0, 1), tok.m_id(-1, 0), tok.m_id(0, -1)]

    class Walker:
        def __init__(self, *a):
            self.k, self.rss = 0, False

        def _next(self, ids):
            lp = np.full(tok.vocab_size, -50.0)
            if self.rss and tok.kind(ids[-1]) != "r":
                lp[tok.r_id(-80.0)] = 0.0  # the R of the waypoint just reached
            else:
                lp[square[self.k % 4]] = 0.0
                self.k += 1
            return lp

        def begin(self, head):
            self.rss = head[0] == tok.hdr_rss_id
            return None, self._next(head)

        def after(self, cache, ids, pos, path=None):
            return self._next(ids)

    monkeypatch.setattr(free_mod, "_Reader", Walker)
    recs = read_jsonl(data / "test.jsonl")[:3]
    stopped = predict(recs, m, "free", twin=synthetic, context="step")
    orig = free_mod.decode_free
    monkeypatch.setattr(free_mod, "decode_free", lambda *a, **k: orig(*a, **{**k, "stop_on_repeat": False}))
    full = predict(recs, m, "free", twin=synthetic, context="step")
    for rec, a, b in zip(recs, stopped, full):
        wa, wb = parse_route_text(a["text"]).tolist(), parse_route_text(b["text"]).tolist()
        x, y = rec["meta"]["start"]
        assert wa == [[x, y], [x + 1, y], [x + 1, y + 1], [x, y + 1], [x, y]]
        assert len(wb) > 20 and wb[:5] == wa
    got = [[(q["valid"], q["reason"]) for q in evaluate(synthetic, recs, p, details=True)["queries"]] for p in (stopped, full)]
    assert got[0] == got[1] == [(False, "wrong_endpoints")] * 3
