"""Prepared routing tables stored with the twin (ctmap.routing.tablefile): a freshly loaded twin routes
prepared without anyone calling prepare(), and stored tables are used only on the costs they were
computed on, so routes stay exact."""

import numpy as np
import pytest

from ctmap.routing import Grid, tablefile
from ctmap.twin.model import Twin
from ctmap.twin.synthetic import synthetic_twin

OBJECTIVES = ("inverse-signal", "shortest", "widest")


@pytest.fixture()
def twin_dir(tmp_path):
    d = tmp_path / "twin"
    synthetic_twin(nx=90, ny=70, n_buildings=8, n_bs=2, seed=3).save(d)
    return d


def pairs(twin, k=12, seed=0):
    g = Grid.from_twin(twin)
    cells = np.argwhere(twin.walkable & g.main_component)
    rng = np.random.default_rng(seed)
    out = []
    for a, b in cells[rng.integers(len(cells), size=(k, 2))]:
        if tuple(a) != tuple(b):
            out.append(((a[1] + 0.5, a[0] + 0.5), (b[1] + 0.5, b[0] + 0.5)))
    return out


def test_first_load_prepares_and_stores_then_next_load_reads_them(twin_dir):
    t1 = Twin.load(twin_dir)
    g1 = t1.grid()
    assert g1.tables["tables"] == "prepared"
    files = list((twin_dir / tablefile.DIRNAME).glob("tables-*.npz"))
    assert len(files) == 1
    assert set(g1._alt) == {"inverse-signal", "shortest"} and "bottleneck_tree" in g1._cache

    g2 = Twin.load(twin_dir).grid()
    assert g2.tables["tables"] == "loaded"
    for obj in ("inverse-signal", "shortest"):
        a, b = g1._alt[obj], g2._alt[obj]
        assert np.array_equal(a.lm, b.lm) and np.array_equal(a.delta, b.delta) and a.sym == b.sym
        assert b.walk is g2._walk  # the loaded tables count as the grid's own (scale 1)
        assert g2.bound_scale(obj) == 1.0
    for x, y in zip(g1._cache["bottleneck_tree"], g2._cache["bottleneck_tree"]):
        assert np.array_equal(x, y)


def test_loaded_tables_give_the_same_routes_and_exact_costs(twin_dir, monkeypatch):
    prepared = Twin.load(twin_dir)
    prepared.grid()
    loaded = Twin.load(twin_dir)
    assert loaded.grid().tables["tables"] == "loaded"
    monkeypatch.setenv("CTMAP_TABLES", "off")
    plain = Twin.load(twin_dir)  # no tables at all: plain Dijkstra / Prim, the independent reference
    assert plain.grid().tables["tables"] == "off" and not plain.grid()._alt
    for obj in OBJECTIVES:
        for s, d in pairs(prepared):
            a, b, c = (t.route(s, d, objective=obj) for t in (prepared, loaded, plain))
            assert np.array_equal(a.cells, b.cells)  # same tables, same search, same ties
            assert b.cost == pytest.approx(c.cost, rel=1e-9, abs=1e-9)


def test_tables_of_other_costs_are_never_used(twin_dir):
    Twin.load(twin_dir).grid()
    old = next((twin_dir / tablefile.DIRNAME).glob("tables-*.npz"))
    t = Twin.load(twin_dir)
    t.base_stations[0].power_dbm -= 10.0  # other RSS: other costs, another fingerprint
    g = t.grid()
    assert g.tables["tables"] == "prepared"
    assert tablefile.fingerprint(g) != tablefile.fingerprint(Grid.from_twin(Twin.load(twin_dir)))
    assert not old.exists()  # one table file per twin directory: the newest
    # a foreign file put under this grid's own name is refused by the fingerprint inside it
    fresh = Grid.from_twin(Twin.load(twin_dir))
    target = tablefile.table_path(twin_dir, fresh)
    target.parent.mkdir(exist_ok=True)
    next(target.parent.glob("tables-*.npz")).rename(target)
    assert tablefile.load_tables(fresh, target) == ()


def test_a_damaged_file_is_ignored_and_replaced(twin_dir):
    g = Twin.load(twin_dir).grid()
    path = tablefile.table_path(twin_dir, g)
    path.write_bytes(b"not a table file")
    t = Twin.load(twin_dir)
    assert t.grid().tables["tables"] == "prepared"
    assert Twin.load(twin_dir).grid().tables["tables"] == "loaded"
    s, d = pairs(t, k=2)[0]
    assert t.route(s, d).cost > 0


def test_a_directory_that_cannot_be_written_still_routes_prepared(twin_dir, monkeypatch):
    def refuse(grid, path):
        raise PermissionError(13, "Permission denied", str(path))

    monkeypatch.setattr(tablefile, "save_tables", refuse)
    t = Twin.load(twin_dir)
    assert t.grid().tables["tables"] == "prepared" and t.grid()._alt
    assert not list(twin_dir.glob(f"{tablefile.DIRNAME}/tables-*.npz"))
    s, d = pairs(t, k=2)[0]
    assert t.route(s, d).cost > 0


def test_switched_off_and_in_memory_twins_prepare_nothing(twin_dir, monkeypatch):
    assert synthetic_twin(nx=40, ny=30, n_buildings=2, n_bs=1, seed=1).grid().tables is None  # no directory
    monkeypatch.setenv("CTMAP_TABLES", "off")
    assert Twin.load(twin_dir).grid().tables["tables"] == "off"
    assert not (twin_dir / tablefile.DIRNAME).exists()


def test_a_live_update_inherits_instead_of_loading(twin_dir):
    t = Twin.load(twin_dir)
    t.grid()
    t.base_stations[1].power_dbm += 3.0
    t.invalidate()
    g = t.grid()
    assert g.tables is None  # inherited from the previous version's grid (Grid.inherit), not re-prepared
    assert "shortest" in g._alt


def test_a_built_twin_ships_its_tables(small_twin_dir):
    assert list((small_twin_dir / tablefile.DIRNAME).glob("tables-*.npz"))  # written with the build
    assert Twin.load(small_twin_dir).grid().tables["tables"] == "loaded"
