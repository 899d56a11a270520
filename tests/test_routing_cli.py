"""``ctmap route`` / ``ctmap compare``: JSON shape, tables, figure, and one-line errors with exit 2."""

from __future__ import annotations

import json

import numpy as np
import pytest
from typer.testing import CliRunner

from ctmap.interfaces.cli import app

STATS = {"length_m", "mean_rss_dbm", "std_rss_dbm", "min_rss_dbm", "p10_rss_dbm", "cum_power_mw", "outage_m",
         "outage_share", "handovers"}


@pytest.fixture(scope="module")
def twin_dir(tmp_path_factory, synthetic):
    d = tmp_path_factory.mktemp("rt") / "twin"
    t = synthetic.copy()
    walk = t.walkable.copy()
    walk[:, 116] = False  # a wall: cells east of x = 116 m are cut off
    t.walkable = walk
    t.save(d)
    return d


def run(*args):
    return CliRunner().invoke(app, [str(a) for a in args])


def test_route_json_shape(twin_dir, tmp_path):
    gj = tmp_path / "r.geojson"
    res = run("route", twin_dir, "--from", "2.5,2.5", "--to", "61.5,40.5", "--objective", "widest", "--json",
              "--geojson", gj)
    assert res.exit_code == 0, res.output
    d = json.loads(res.stdout)
    assert {"objective", "path", "cost", "stats", "snap"} <= set(d)
    assert d["objective"] == "widest" and d["path"][0] == [2.5, 2.5] and d["path"][-1] == [61.5, 40.5]
    assert all(len(p) == 2 for p in d["path"])
    assert STATS <= set(d["stats"]) and set(d["snap"]) == {"start_m", "end_m"}
    assert d["cost"] == pytest.approx(-d["stats"]["min_rss_dbm"])
    doc = json.loads(gj.read_text())
    assert doc["features"][0]["geometry"]["coordinates"] == d["path"]


def test_route_table_snap_and_detour(twin_dir):
    res = run("route", twin_dir, "--from", "-3,2.5", "--to", "61.5,40.5", "--snap", "--max-detour", "0.1")
    assert res.exit_code == 0, res.output
    assert "length m" in res.stdout and "snapped: start moved 3.5 m" in res.stdout


@pytest.mark.parametrize("args, word", [
    (("--from", "-40,2", "--to", "60,40"), "OutOfBounds"),
    (("--from", "2.5,2.5", "--to", "116.5,40.5"), "InsideBuilding"),
    (("--from", "2.5,2.5", "--to", "118.5,40.5"), "NoRoute"),
    (("--from", "2.5,2.5", "--to", "61.5,40.5", "--objective", "fastest"), "InvalidQuery"),
    (("--from", "2.5", "--to", "61.5,40.5"), "InvalidQuery"),
])
def test_route_errors_one_line_exit_2(twin_dir, args, word):
    res = run("route", twin_dir, *args)
    assert res.exit_code == 2
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and word in lines[0] and "Traceback" not in res.output
    if word in ("OutOfBounds", "InsideBuilding"):
        assert "nearest walkable cell" in lines[0] and "m away" in lines[0]


def test_compare_table_and_figure(twin_dir, tmp_path):
    fig = tmp_path / "cmp.png"
    res = run("compare", twin_dir, "--from", "2.5,2.5", "--to", "100.5,70.5", "--figure", fig)
    assert res.exit_code == 0, res.output
    for name in ("shortest", "paper", "inverse-signal", "widest", "coverage", "balanced"):
        assert name in res.stdout
    assert fig.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    res = run("compare", twin_dir, "--from", "2.5,2.5", "--to", "100.5,70.5", "--figure", fig, "--json")
    d = json.loads(res.stdout)
    assert len(d["routes"]) == 6 and d["figure"] == str(fig)


def test_route_on_movingai_map(tmp_path):
    p = tmp_path / "m.map"
    rows = ["." * 8] * 8
    p.write_text("type octile\nheight 8\nwidth 8\nmap\n" + "\n".join(rows) + "\n")
    res = run("route", p, "--from", "0.5,0.5", "--to", "7.5,3.5", "--objective", "shortest", "--json")
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["cost"] == pytest.approx(4 + 3 * np.sqrt(2))
    res = run("route", p, "--from", "0.5,0.5", "--to", "7.5,3.5")
    assert res.exit_code == 2 and "InvalidQuery" in res.stderr
