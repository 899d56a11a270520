"""LiveTwin, the live-update engine: updates return new Twin values, old ones stay as they were,
versions and rollback, all-or-nothing batches, re-planning against the previous version."""

import numpy as np
import pytest

from ctmap.errors import InvalidEvent
from ctmap.raster import largest_component
from ctmap.twin import LiveTwin, Twin
from ctmap.twin.updates import apply_event, live_of


def _maps(t):
    return t.path_gain.copy(), t.walkable.copy(), t.rss_dbm.copy(), [b.to_dict() for b in t.base_stations]


def _same(t, maps):
    pg, wk, rss, bss = maps
    return (np.array_equal(t.path_gain, pg) and np.array_equal(t.walkable, wk) and np.array_equal(t.rss_dbm, rss)
            and [b.to_dict() for b in t.base_stations] == bss)


def test_apply_returns_a_new_twin_and_leaves_the_old_one(synthetic):
    t0 = synthetic.copy()
    maps0 = _maps(t0)
    live = LiveTwin(t0)
    assert live.twin is t0 and live.version == 1 and live.previous is None
    bs = t0.base_stations[0]
    r = live.apply({"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm - 10, "who": "test"})
    t1 = live.twin
    assert t1 is not t0 and t1.version == r["version"] == 2 and t0.version == 1
    assert _same(t0, maps0)  # the old value is untouched
    assert r["recomputed"]["traced_bs"] == [] and r["recomputed"]["rescaled"] == [bs.name]
    assert r["event"] == {"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm - 10, "who": "test"}
    assert set(r["timings_s"]) >= {"validate_s", "derive_s", "total_s"}
    assert r["coverage_fraction"] == t1.coverage_fraction
    assert t1.path_gain is t0.path_gain  # a power change traces nothing and shares the gains
    ref = t0.copy()
    ref.base_stations[0].power_dbm -= 10
    ref.invalidate()
    assert np.array_equal(t1.rss_dbm, ref.rss_dbm) and np.array_equal(t1.sinr_db, ref.sinr_db)
    assert live.previous["version"] == 1 and live.previous["rss_dbm"] is t0.rss_dbm
    # the in-place compatibility function gives the same new version
    t2 = synthetic.copy()
    apply_event(t2, {"type": "set_power", "bs": bs.name, "power_dbm": bs.power_dbm - 10})
    assert t2.version == 2 and np.array_equal(t2.rss_dbm, t1.rss_dbm)
    assert live_of(t2).twin is t2 and "_live" not in t2.copy().__dict__


def test_versions_state_at_and_rollback(synthetic):
    t0 = synthetic.copy()
    maps0 = _maps(t0)
    live = LiveTwin(t0)
    a, b = (bs.name for bs in t0.base_stations[:2])
    live.apply({"type": "disable_bs", "bs": a})
    t2 = live.twin
    maps2 = _maps(t2)
    live.apply({"type": "set_power", "bs": b, "power_dbm": 20.0}, who="tester")
    assert [v["version"] for v in live.versions()] == [1, 2, 3]
    assert [v["who"] for v in live.versions()][2] == "tester"
    assert _same(live.state_at(2), maps2) and _same(live.state_at(1), maps0)
    with pytest.raises(InvalidEvent, match="does not exist"):
        live.state_at(9)
    r = live.rollback(1)
    assert r["version"] == 4 and r["event"] == {"type": "rollback", "to_version": 1}
    assert _same(live.twin, maps0) and live.twin.version == 4
    assert _same(t0, maps0) and t0.version == 1 and _same(t2, maps2) and t2.version == 2  # earlier values kept
    assert [v["event"]["type"] if v["event"] else "build" for v in live.versions()] == \
        ["build", "disable_bs", "set_power", "rollback"]
    assert live.twin.info()["events"] == 3


def test_a_bad_batch_changes_nothing(synthetic):
    t0 = synthetic.copy()
    maps0 = _maps(t0)
    live = LiveTwin(t0)
    bs = t0.base_stations[0].name
    with pytest.raises(InvalidEvent, match="event #2: unknown base station"):
        live.apply_events([{"type": "set_power", "bs": bs, "power_dbm": 10}, {"type": "disable_bs", "bs": "nope"}])
    with pytest.raises(InvalidEvent) as err:
        live.apply({"type": "disable_bs", "bs": "nope"})
    assert err.value.message == "unknown base station 'nope'; this twin has " + \
        ", ".join(b.name for b in t0.base_stations)
    with pytest.raises(InvalidEvent, match="non-empty list"):
        live.apply_events([])
    assert live.twin is t0 and live.version == 1 and _same(t0, maps0) and len(live.versions()) == 1
    # a batch is validated against the state its earlier events make: obstacle names evolve
    box = {"type": "add_obstacle", "name": "crate", "box": {"center_m": [30.0, 30.0], "size_m": [2, 2, 2]}}
    evs = live.prevalidate([box, {"type": "remove_obstacle", "name": "crate"}])
    assert [e["type"] for e in evs] == ["add_obstacle", "remove_obstacle"] and evs[0]["height_m"] == 2.0
    with pytest.raises(InvalidEvent, match="event #2: an obstacle named 'crate' exists"):
        live.prevalidate([box, box])
    with pytest.raises(InvalidEvent, match="no obstacle named 'crate'"):
        live.prevalidate([{"type": "remove_obstacle", "name": "crate"}])


def test_a_failed_step_rolls_the_batch_back(synthetic):
    """A batch that passes validation but fails in the engine (the synthetic twin has no scene to
    re-trace a moved BS) is undone by a logged rollback; the earlier Twin values stay as they were."""
    t0 = synthetic.copy()
    maps0 = _maps(t0)
    live = LiveTwin(t0)
    bs = t0.base_stations[0].name
    with pytest.raises(InvalidEvent, match="no ray-tracing scene"):
        live.apply_events([{"type": "set_power", "bs": bs, "power_dbm": 10},
                           {"type": "move_bs", "bs": bs, "position_m": [10.0, 10.0, 20.0]}])
    assert live.version == 3 and _same(live.twin, maps0) and _same(t0, maps0)
    log = live.versions()
    assert log[-1]["who"] == "(failed batch)" and log[-1]["event"] == {"type": "rollback", "to_version": 1}


def test_replan_knows_the_previous_version_and_the_grid_is_inherited(synthetic):
    t0 = synthetic.copy()
    t0.grid().prepare()
    live = LiveTwin(t0)
    iy, ix = np.nonzero(largest_component(t0.walkable))
    s, e = (ix[0] + 0.5, iy[0] + 0.5), (ix[-1] + 0.5, iy[-1] + 0.5)
    routes = [t0.route(s, e, objective=o) for o in ("shortest", "widest", "paper")]
    old_grid = t0.cached_grid()
    live.apply({"type": "disable_bs", "bs": t0.base_stations[0].name})
    assert live.twin.cached_grid() is old_grid and t0.cached_grid() is old_grid
    rep = live.replan(routes, threads=1)
    rows = {r["objective"]: r for r in rep["routes"]}
    assert rep["twin_version"] == 2 and "kept" in rows["shortest"] and "kept" not in rows["paper"]
    for o, row in rows.items():
        assert row["route"]["cost"] == pytest.approx(live.twin.route(s, e, objective=o).cost, rel=1e-9)
    assert t0.route(s, e, objective="widest").cost == routes[1].cost  # the old value still routes as before


def test_live_twin_of_a_directory_saves_each_version(synthetic, tmp_path):
    d = synthetic.copy().save(tmp_path / "tw")
    live = LiveTwin(d)
    bs = live.twin.base_stations[1].name
    r = live.apply({"type": "disable_bs", "bs": bs}, save=True)
    assert "save_s" in r["timings_s"] and (d / "versions" / "v2.json").is_file()
    assert not (d / "versions" / "v2.npz").exists()  # an on/off change stores no arrays
    back = Twin.load(d)
    assert back.version == 2 and not back.base_stations[1].enabled
    assert [v["version"] for v in LiveTwin(d).versions()] == [1, 2]
    live.rollback(1, save=True)
    assert Twin.load(d).version == 3 and Twin.load(d).base_stations[1].enabled
    with pytest.raises(InvalidEvent, match="no directory"):
        LiveTwin(synthetic.copy()).apply({"type": "disable_bs", "bs": bs}, save=True)


@pytest.mark.parametrize("bad, msg", [
    ({"box": {"center_m": [30.0, 30.0], "size_m": [2, 2, 2], "yaw_deg": "north"}}, "'yaw_deg' must be a number"),
    ({"box": {"center_m": [30.0, 30.0], "size_m": [2, 2, 2], "yaw_deg": float("nan")}}, "'yaw_deg' must be a number"),
    ({"box": {"center_m": [30.0, 30.0], "size_m": [2, 2, 2]}, "z0_m": "low"}, "'z0_m' must be a number"),
    ({"box": {"center_m": [30.0, 30.0], "size_m": [2, 2, 2]}, "z0_m": float("inf")}, "'z0_m' must be a number"),
])
def test_non_numeric_obstacle_fields_are_invalid_events(synthetic, bad, msg):
    """A rotation or base height that is not a finite number is refused as a bad event (it raised
    ValueError / a GEOS error, or was accepted as infinity, before)."""
    live = LiveTwin(synthetic.copy())
    with pytest.raises(InvalidEvent, match=msg):
        live.apply({"type": "add_obstacle", "name": "crate", **bad})
    assert live.version == 1
