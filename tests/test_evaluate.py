"""The evaluation harness: exact scores for the oracle, each broken-route kind, metric references."""

import itertools
import math

import numpy as np
import pytest

from ctmap.errors import InvalidInput
from ctmap.fileio import read_jsonl
from ctmap.routing import path_cost
from ctmap.semantic.dataset import build_dataset, route_record
from ctmap.semantic.evaluate import (
    FAILURE_REASONS,
    discrete_frechet,
    edit_distance,
    evaluate,
    greedy_route,
    markdown_table,
)
from ctmap.semantic.routetext import assistant_text, check_route_text, format_route_text


@pytest.fixture(scope="module")
def test_records(synthetic, tmp_path_factory):
    out = tmp_path_factory.mktemp("ev") / "D"
    build_dataset(synthetic, pairs=100, seed=1, out=out, split="pair", val_fraction=0.0)
    return read_jsonl(out / "test.jsonl")


def _texts(records):
    return [{"id": r["id"], "text": assistant_text(r)} for r in records]


def test_oracle_scores_exactly(synthetic, test_records):
    res = evaluate(synthetic, test_records, _texts(test_records), builtin=["oracle"])
    for row in res["rows"]:
        assert (row["success"], row["coverage"], row["optimality"], row["edit_distance"], row["frechet_m"]) == \
            (100.0, 100.0, 100.0, 0.0, 0.0)
        assert row["n"] == len(test_records) == 20
    assert all(v == 0 for f in res["failures"].values() for v in f.values())


def test_builtin_rows_are_sane(synthetic, test_records):
    res = evaluate(synthetic, test_records, builtin=True)
    rows = {r["model"]: r for r in res["rows"]}
    assert list(rows) == ["oracle", "shortest", "paper", "greedy"]
    assert rows["shortest"]["success"] == 100.0 and rows["paper"]["success"] == 100.0
    for name in ("shortest", "paper", "greedy"):
        assert rows[name]["coverage"] <= 100.0
    # the shortest route is never optimal for inverse-signal unless it coincides with the oracle
    assert rows["shortest"]["coverage"] < 100.0 and rows["shortest"]["edit_distance"] > 0
    table = markdown_table(res)
    assert table.count("\n") == 6 and "| oracle | 100.0 | 100.0 | 100.0 | 0.000 | 0.0 |" in table
    assert "| 100.0-100.0 / 100.0-100.0 |" in table  # the oracle's intervals are a point
    for row in rows.values():
        assert row["n"] == 20 and row["coverage_ci95"][0] <= row["coverage"] <= row["coverage_ci95"][1]
        assert row["success_ci95"][0] <= row["success"] <= row["success_ci95"][1]


def test_coverage_is_mean_cost_ratio_over_all_queries(synthetic, test_records):
    """Recompute coverage by hand for the shortest row, with two queries made invalid."""
    grid = synthetic.grid()
    preds = {}
    expected = []
    for k, r in enumerate(test_records):
        s, d = tuple(r["meta"]["start"]), tuple(r["meta"]["end"])
        if k < 2:
            preds[r["id"]] = "no idea"
            expected.append(0.0)
            continue
        sh = grid.route_cells(s, d, "shortest").cells
        preds[r["id"]] = format_route_text(sh)
        star = grid.route_cells(s, d, "inverse-signal").cells
        expected.append(path_cost(grid, star, "inverse-signal") / path_cost(grid, sh, "inverse-signal"))
    row = evaluate(synthetic, test_records, preds)["rows"][0]
    assert row["coverage"] == pytest.approx(100 * np.mean(expected), rel=1e-9)
    assert row["success"] == pytest.approx(100 * (len(test_records) - 2) / len(test_records))


def _walkable_row_through_building(twin):
    """(y, x0, x1): walkable at x0 and x1, a building between them, walkable route around."""
    w = twin.walkable
    for y in range(5, twin.ny - 5):
        for x0 in range(2, twin.nx - 12):
            if w[y, x0] and not w[y, x0 + 1]:
                for x1 in range(x0 + 2, twin.nx):
                    if w[y, x1]:
                        return y, x0, x1
    raise AssertionError("no building edge found")


def _corner(twin):
    """A cell a with a+(1,1) walkable but a+(1,0) blocked and a+(0,1) walkable."""
    w = twin.walkable
    for y in range(1, twin.ny - 2):
        for x in range(1, twin.nx - 2):
            if w[y, x] and w[y + 1, x + 1] and not w[y, x + 1] and w[y + 1, x]:
                return x, y
    raise AssertionError("no corner found")


def test_each_broken_route_kind_is_invalid_with_its_reason(synthetic):
    grid = synthetic.grid()

    def rec(rid, s, d):
        cells = grid.route_cells(s, d, "inverse-signal").cells
        return route_record(rid, grid, cells, objective="inverse-signal", twin_version=synthetic.version)

    y, x0, x1 = _walkable_row_through_building(synthetic)
    cx, cy = _corner(synthetic)
    records = [rec("through", (x0, y), (x1, y)), rec("corner", (cx, cy), (cx + 1, cy + 1)),
               rec("border", (0, 10), (0, 14)), rec("plain", (0, 20), (12, 24))]
    from ctmap.routing import rasterize_polyline
    from ctmap.semantic.routetext import parse_route_text

    plain_cells = rasterize_polyline(parse_route_text(assistant_text(records[3])))
    k = len(plain_cells) // 2
    looped = np.concatenate([plain_cells[:k + 1], plain_cells[k - 1:k], plain_cells[k:]])
    straight = [(x, y) for x in range(x0, x1 + 1)]
    cases = {
        "unparseable": ("plain", "I am sorry, I cannot compute routes."),
        "wrong_endpoints": ("plain", format_route_text(plain_cells[:-1])),
        "through_building": ("through", format_route_text(straight)),
        "corner_cut": ("corner", format_route_text([(cx, cy), (cx + 1, cy + 1)])),
        "out_of_bounds": ("border", format_route_text([(0, 10), (-1, 11), (-1, 12), (-1, 13), (0, 14)])),
        "jump": ("plain", format_route_text([(0, 20), (12, 24)])),  # one 12.6 m segment > 10 m spacing
        "loop": ("plain", format_route_text(looped)),
    }
    for reason, (rid, text) in cases.items():
        r = next(x for x in records if x["id"] == rid)
        res = evaluate(synthetic, [r], {rid: text})
        row, fails = res["rows"][0], res["failures"]["model"]
        assert row["success"] == 0.0 and row["coverage"] == 0.0, reason
        assert fails[reason] == 1 and sum(fails.values()) == 1, (reason, fails)
        assert row["revisits"] == (reason == "loop"), reason
    # a walk that goes round and stops short fails its end first; the row still counts the revisit
    circling = format_route_text(np.concatenate([plain_cells[:k + 1], plain_cells[k - 1:k + 1]]))
    res = evaluate(synthetic, [records[3]], {"plain": circling})
    assert res["failures"]["model"]["wrong_endpoints"] == 1 and res["rows"][0]["revisits"] == 1
    assert "1 revisit a waypoint" in markdown_table(res)
    res = evaluate(synthetic, records, {})
    assert res["failures"]["model"]["missing"] == 4
    assert set(res["failures"]["model"]) == set(FAILURE_REASONS)


def test_polyline_outputs_are_rasterised(synthetic):
    grid = synthetic.grid()
    # a long straight walkable row: two waypoints 8 m apart are a valid route at 10 m spacing
    y = 0
    cells = grid.route_cells((0, y), (8, y), "shortest").cells
    assert check_route_text(grid, "Route (x, y): (0, 0) (8, 0)", (0, 0), (8, 0), max_segment_m=10)[1] is None
    assert check_route_text(grid, "(0, 0) (8, 0)", (0, 0), (8, 0), max_segment_m=5)[1] == "jump"
    assert len(cells) == 9


def _lev(a, b):
    d = np.zeros((len(a) + 1, len(b) + 1), int)
    d[:, 0] = range(len(a) + 1)
    d[0, :] = range(len(b) + 1)
    for i, j in itertools.product(range(1, len(a) + 1), range(1, len(b) + 1)):
        d[i, j] = min(d[i - 1, j] + 1, d[i, j - 1] + 1, d[i - 1, j - 1] + (a[i - 1] != b[j - 1]))
    return d[-1, -1]


def _frechet_ref(p, q):
    from functools import lru_cache

    @lru_cache(None)
    def c(i, j):
        d = math.dist(p[i], q[j])
        if i == 0 and j == 0:
            return d
        if i == 0:
            return max(c(0, j - 1), d)
        if j == 0:
            return max(c(i - 1, 0), d)
        return max(min(c(i - 1, j), c(i - 1, j - 1), c(i, j - 1)), d)

    return c(len(p) - 1, len(q) - 1)


def test_metrics_against_plain_definitions():
    rng = np.random.default_rng(0)
    for _ in range(40):
        a = [tuple(v) for v in rng.integers(0, 4, size=(rng.integers(1, 12), 2))]
        b = [tuple(v) for v in rng.integers(0, 4, size=(rng.integers(1, 12), 2))]
        assert edit_distance(a, b) == pytest.approx(_lev(a, b) / max(len(a), len(b)))
        p, q = rng.normal(size=(rng.integers(1, 9), 2)), rng.normal(size=(rng.integers(1, 9), 2))
        assert discrete_frechet(p, q) == pytest.approx(_frechet_ref([tuple(v) for v in p], [tuple(v) for v in q]))
    line = np.stack([np.arange(10.0), np.zeros(10)], 1)
    assert discrete_frechet(line, line + [0, 3]) == pytest.approx(3.0)
    assert edit_distance(line.astype(int), line.astype(int)) == 0.0


def test_greedy_heuristic(synthetic):
    grid = synthetic.grid()
    path = greedy_route(grid, (0, 0), (5, 0))
    assert path[0].tolist() == [0, 0] and path[-1].tolist() == [5, 0]
    from ctmap.routing import validate_cells

    assert validate_cells(grid, path) is None


def test_bad_inputs(synthetic, test_records):
    with pytest.raises(InvalidInput):
        evaluate(synthetic, [], [])
    with pytest.raises(InvalidInput):
        evaluate(synthetic, test_records)  # nothing to evaluate
    with pytest.raises(InvalidInput):
        evaluate(synthetic, test_records, [{"text": "no id"}])
    with pytest.raises(InvalidInput):
        evaluate(synthetic, test_records + test_records[:1], [])
    with pytest.raises(InvalidInput):
        evaluate(synthetic, test_records, builtin=["bogus"])
    res = evaluate(synthetic, test_records, [{"id": "zzz", "text": ""}])
    assert any("not in the test records" in w for w in res["warnings"])


def test_integration_small_twin(small_twin, tmp_path):
    """On the small ray-traced twin: dataset routes validate and the oracle scores exactly."""
    build_dataset(small_twin, pairs=40, seed=0, out=tmp_path / "D")
    recs = read_jsonl(tmp_path / "D" / "test.jsonl")
    res = evaluate(small_twin, recs, _texts(recs), builtin=True)
    rows = {r["model"]: r for r in res["rows"]}
    for name in ("oracle", "model"):
        row = rows[name]
        assert (row["success"], row["coverage"], row["optimality"], row["edit_distance"]) == (100.0, 100.0, 100.0, 0.0)
    assert rows["shortest"]["success"] == 100.0 and rows["shortest"]["coverage"] < 100.0


def test_oracle_is_replanned_on_another_twin_version(synthetic, test_records):
    t = synthetic.copy()
    t.manifest["version"] = synthetic.version + 1
    res = evaluate(t, test_records[:5], _texts(test_records[:5]), builtin=["oracle"])
    assert len(res["warnings"]) == 5 and "replanned" in res["warnings"][0]
    rows = {r["model"]: r for r in res["rows"]}
    assert rows["oracle"]["success"] == 100.0 and rows["oracle"]["edit_distance"] == 0.0
    # the same signal map: the dataset's answers are still optimal
    assert rows["model"]["coverage"] == pytest.approx(100.0)


def test_record_cost_keeps_a_zero_lam_and_threshold(synthetic, test_records):
    """A record's ``lam = 0`` (balanced = shortest) and ``threshold_dbm = 0`` are its options, not
    "unset": the harness scores J with them, as training reads them."""
    from ctmap.semantic.routetext import cost_options, record_cost

    grid = synthetic.grid()
    rec = test_records[0]
    cells = grid.route_cells(tuple(rec["meta"]["start"]), tuple(rec["meta"]["end"]), "shortest").cells
    bal = {**rec, "meta": {**rec["meta"], "objective": "balanced", "lam": 0}}
    assert cost_options(bal) == {"threshold_dbm": -100.0, "lam": 0.0}
    assert record_cost(grid, cells, bal) == pytest.approx(path_cost(grid, cells, "shortest"))
    cov = {**rec, "meta": {**rec["meta"], "objective": "coverage", "threshold_dbm": 0.0}}
    assert record_cost(grid, cells, cov) == pytest.approx(path_cost(grid, cells, "coverage", threshold_dbm=0.0))
    assert cost_options({"meta": {}}) == {"threshold_dbm": -100.0, "lam": 1.0}


def test_bootstrap_intervals_cover_the_estimate_and_match_the_normal_approximation():
    from ctmap.semantic.evaluate import bootstrap_ci95

    rng = np.random.default_rng(5)
    n = 400
    valid = rng.random(n) < 0.6
    ratios = np.where(valid, rng.uniform(0.5, 1.0, n), 0.0)
    optimal = list(rng.random(valid.sum()) < 0.3)
    edits = list(rng.uniform(0, 0.4, valid.sum()))
    ci = bootstrap_ci95(list(ratios), list(valid), optimal, edits)
    p = valid.mean()
    half = 1.96 * np.sqrt(p * (1 - p) / n) * 100  # normal approximation of a proportion's interval
    lo, hi = ci["success_ci95"]
    assert lo < 100 * p < hi and abs((hi - lo) / 2 - half) < 0.15 * half
    cov = 100 * ratios.mean()
    se = 100 * ratios.std(ddof=1) / np.sqrt(n)
    lo, hi = ci["coverage_ci95"]
    assert lo < cov < hi and abs((hi - lo) / 2 - 1.96 * se) < 0.15 * 1.96 * se
    assert ci["optimality_ci95"][0] < 100 * np.mean(optimal) < ci["optimality_ci95"][1]
    assert ci["edit_distance_ci95"][0] < np.mean(edits) < ci["edit_distance_ci95"][1]
    assert bootstrap_ci95(list(ratios), list(valid), optimal, edits) == ci  # fixed seed: reproducible
    none = bootstrap_ci95([0.0] * 5, [False] * 5, [], [])
    assert none["success_ci95"] == [0.0, 0.0] and none["optimality_ci95"] is None and none["edit_distance_ci95"] is None
    assert bootstrap_ci95([], [], [], []) == dict.fromkeys(none)
