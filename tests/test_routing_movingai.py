"""``shortest`` against the published optimal lengths of the Moving AI street benchmarks.

The ``.scen`` optimal lengths assume octile moves without corner cutting, our movement rule. A sample
(every 25th problem of every file) runs in the normal suite; the full files run with ``-m slow`` and
in ``benchmarks/routing.py``.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from ctmap.routing import Grid, validate_cells
from ctmap.routing.movingai import read_scen

DATA = Path(__file__).resolve().parents[1].parent / "shared" / "external" / "movingai_street"
MAPS = sorted(p.name for p in DATA.glob("*.map")) if DATA.exists() else []
pytestmark = pytest.mark.skipif(not MAPS, reason=f"Moving AI street maps not found under {DATA}")


def check_file(map_name: str, every: int) -> tuple[int, int]:
    grid = Grid.from_movingai(DATA / map_name)
    probs = read_scen(DATA / f"{map_name}.scen")[::every]
    matched = 0
    for p in probs:
        assert p["map"] == map_name and (p["width"], p["height"]) == (grid.nx, grid.ny)
        r = grid.route_cells(p["start"], p["goal"], "shortest")
        assert validate_cells(grid, r.cells) is None
        assert abs(r.cost - p["optimal"]) <= 1e-4, (map_name, p)
        matched += 1
    return matched, len(probs)


@pytest.mark.parametrize("map_name", MAPS)
def test_movingai_sample(map_name):
    matched, total = check_file(map_name, every=25)
    assert matched == total > 30


@pytest.mark.slow
@pytest.mark.parametrize("map_name", MAPS)
def test_movingai_full(map_name):
    matched, total = check_file(map_name, every=1)
    assert matched == total > 900


def test_map_reader_rows_and_chars(tmp_path):
    p = tmp_path / "t.map"
    p.write_text("type octile\nheight 2\nwidth 3\nmap\n.@G\nTS.\n")
    g = Grid.from_movingai(p)
    assert g.walkable.tolist() == [[True, False, True], [False, True, True]]
    from ctmap.errors import InvalidInput

    (tmp_path / "bad.map").write_text("type octile\nmap\n...\n")
    with pytest.raises(InvalidInput):
        Grid.from_movingai(tmp_path / "bad.map")
