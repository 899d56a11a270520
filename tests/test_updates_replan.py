"""Re-planning after power and on/off events equals a fresh search on a freshly built grid."""

import numpy as np
import pytest

from ctmap.routing import Grid
from ctmap.routing.objectives import OBJECTIVES
from ctmap.twin.updates import replan


def _pairs(twin, n=4, seed=1):
    from ctmap.raster import largest_component

    iy, ix = np.nonzero(largest_component(twin.walkable))
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n):
        a, b = rng.integers(len(ix), size=2)
        out.append(((ix[a] + 0.5, iy[a] + 0.5), (ix[b] + 0.5, iy[b] + 0.5)))
    return out


def test_replan_after_power_events_equals_a_fresh_grid(synthetic):
    t = synthetic.copy()
    t.grid().prepare()  # inherited bounds (scaled) are what the re-plans use
    pairs = _pairs(t)
    routes = [t.route(s, e, objective=o) for s, e in pairs for o in OBJECTIVES]
    bs = t.base_stations[0]
    for ev in ({"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm - 6},
               {"type": "disable_bs", "bs": bs.name}, {"type": "enable_bs", "bs": bs.name},
               {"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm + 9}):
        t.apply(ev)
        rep = replan(t, routes)
        fresh = Grid.from_twin(t.copy())  # nothing inherited
        for row, r in zip(rep["routes"], routes):
            want = fresh.route(row["start"], row["end"], objective=row["objective"])
            got = row["route"]
            assert got["cost"] == pytest.approx(want.cost, rel=1e-9, abs=1e-12), (ev, row["objective"])
            assert got["stats"]["length_m"] == pytest.approx(want.stats["length_m"], rel=1e-9) or \
                row["objective"] in ("inverse-signal", "paper")  # equal-cost ties may differ in length
            if row["objective"] == "shortest":
                assert got["stats"]["cum_power_ratio"] == pytest.approx(want.stats["cum_power_ratio"], rel=1e-9)
        routes = [t.route(s, e, objective=o) for s, e in pairs for o in OBJECTIVES]


def _json_equal(a, b):
    """Rows of two reports are equal (NaN-free floats compared exactly)."""
    import json

    return json.dumps(a, sort_keys=True) == json.dumps(b, sort_keys=True)


def test_parallel_replan_equals_serial_replan_and_a_fresh_grid(synthetic):
    """Two threads re-plan exactly what one thread re-plans (same cells, costs, statistics, same
    row order, kept routes included), and both equal a search on a freshly built grid."""
    serial, par = synthetic.copy(), synthetic.copy()
    for t in (serial, par):
        t.grid().prepare()
    pairs = _pairs(serial, n=5, seed=3)
    objs = ("widest", "inverse-signal", "coverage", "balanced", "shortest", "paper")
    plan = [(s, e, o) for s, e in pairs for o in objs]
    r_ser = [serial.route(s, e, objective=o) for s, e, o in plan]
    r_par = [par.route(s, e, objective=o) for s, e, o in plan]
    bs = serial.base_stations[0]
    for ev in ({"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm - 6},
               {"type": "disable_bs", "bs": bs.name}, {"type": "enable_bs", "bs": bs.name},
               {"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm + 4}):
        serial.apply(dict(ev))
        par.apply(dict(ev))
        a = replan(serial, r_ser, threads=1)
        b = replan(par, r_par, threads=2)
        assert [r["index"] for r in b["routes"]] == list(range(len(plan)))
        assert _json_equal(a["routes"], b["routes"]), ev
        assert a["changed"] == b["changed"]
        assert any("kept" in r for r in a["routes"]) or ev["type"] != "disable_bs"
        fresh = Grid.from_twin(par.copy())
        for row in b["routes"]:
            want = fresh.route(row["start"], row["end"], objective=row["objective"])
            assert row["route"]["cost"] == pytest.approx(want.cost, rel=1e-9, abs=1e-12), (ev, row["objective"])
            if row["objective"] in ("widest", "shortest", "coverage"):  # unique tie-breaks: same cells
                assert row["route"]["stats"]["length_m"] == pytest.approx(want.stats["length_m"], rel=1e-12)
        r_ser = [serial.route(s, e, objective=o) for s, e, o in plan]
        r_par = [par.route(s, e, objective=o) for s, e, o in plan]


def test_replan_threads_follow_ctmap_threads(synthetic, monkeypatch):
    """CTMAP_THREADS=1 keeps the serial path; a bad value is a clear error."""
    from ctmap.errors import InvalidQuery
    from ctmap.routing.workspace import search_threads

    monkeypatch.setenv("CTMAP_THREADS", "1")
    assert search_threads() == 1
    t = synthetic.copy()
    (s, e), = _pairs(t, n=1)
    r = [t.route(s, e, objective="widest"), t.route(s, e, objective="coverage")]
    t.apply({"type": "disable_bs", "bs": t.base_stations[0].name})
    rep = replan(t, r)
    assert [row["index"] for row in rep["routes"]] == [0, 1]
    monkeypatch.setenv("CTMAP_THREADS", "two")
    with pytest.raises(InvalidQuery):
        search_threads()
