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
