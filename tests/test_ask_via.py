"""Via points and avoid areas from words to the route and its explanation; filler and paraphrases;
one place, one landmark (issue #20)."""

import json

import numpy as np
import pytest
from shapely.geometry import Point, Polygon
from typer.testing import CliRunner

from ctmap.errors import CTMapError, InvalidQuery, NotUnderstood
from ctmap.interfaces.cli import app
from ctmap.semantic import meaning
from ctmap.semantic.ask import ask
from ctmap.semantic.parser import parse_query
from ctmap.twin.model import Landmark, Twin
from ctmap.twin.places import MERGE_RADIUS_M, merge_landmarks
from test_parser import landmark_twin, lm


@pytest.fixture(scope="module")
def twin():
    return landmark_twin()


def _legs(twin, points, objective="inverse-signal"):
    """Independent reference: each leg planned on its own, joined at the via cells."""
    legs = [twin.route(a, b, objective=objective).cells for a, b in zip(points, points[1:])]
    return np.concatenate([legs[0]] + [c[1:] for c in legs[1:]])


def test_via_landmark_routes_through_it_in_order(twin):
    res = ask(twin, "from Kamppi Chapel to the Old Market Hall via Kiasma")
    via = lm(twin, "Kiasma")
    assert res["request"]["via"] == [list(via)] and res["request"]["avoid"] == []
    ref = _legs(twin, [lm(twin, "Kamppi Chapel"), via, lm(twin, "Old Market Hall")])
    path = np.asarray(res["route"]["path"])
    assert np.allclose(path, (ref + 0.5) * twin.cell_size)
    assert "via Kiasma as asked" in res["answer"] and "longer than the shortest route" in res["answer"]


def test_two_via_points_keep_their_order(twin):
    r = parse_query("from (5, 5) to (110, 80) via (60, 10) then (100, 40)", twin)
    assert r.via == [(60.0, 10.0), (100.0, 40.0)]
    r = parse_query("from (5, 5) to (110, 80) passing by (60, 10), shortest", twin)
    assert r.via == [(60.0, 10.0)] and r.objective == "shortest"


def test_avoid_area_is_kept_out_of_the_route(twin):
    res = ask(twin, "shortest from Kamppi Chapel to the Old Market Hall avoiding the Ateneum")
    req = res["request"]
    assert [a["name"] for a in req["avoid"]] == ["Ateneum Art Museum"] and req["via"] == []
    area = Polygon(req["avoid"][0]["polygon"])
    assert area.contains(Point(lm(twin, "Ateneum Art Museum")))  # the disc around it (no footprints here)
    assert not any(area.contains(Point(p)) for p in res["route"]["path"])
    plain = twin.route(req["start"], req["end"], objective="shortest")
    assert any(area.contains(Point(p)) for p in plain.path_m), "the test needs an area on the shortest route"
    assert res["route"]["stats"]["length_m"] > plain.stats["length_m"]
    pct = 100 * (res["route"]["stats"]["length_m"] - plain.stats["length_m"]) / plain.stats["length_m"]
    assert "avoids Ateneum Art Museum as asked" in res["answer"] and f"{pct:.0f}% longer than the shortest" in res["answer"]


@pytest.mark.parametrize("text", ["from (5, 5) to (110, 80) keep away from the Ateneum",
                                  "from (5, 5) to (110, 80), not through the Ateneum",
                                  "from (5, 5) to (110, 80) without passing the Ateneum",
                                  "from (5, 5) to (110, 80) steer clear of Ateneum"])
def test_avoid_phrasings(twin, text):
    assert [a["name"] for a in parse_query(text, twin).avoid] == ["Ateneum Art Museum"]


def test_point_inside_an_avoid_area_is_refused(twin):
    with pytest.raises(InvalidQuery, match="inside an area to avoid"):
        ask(twin, f"from ({lm(twin, 'Ateneum Art Museum')[0]}, {lm(twin, 'Ateneum Art Museum')[1]}) to (110, 80) "
                  "avoiding the Ateneum")


@pytest.mark.parametrize("text,names", [("from (5, 5) to (110, 80) via the library", "library"),
                                        ("from (5, 5) to (110, 80) avoiding (50, 50)", "not a point"),
                                        ("from (5, 5) to (110, 80) avoid", "missing"),
                                        ("from (5, 5) to (110, 80) for the stairs", "stairs"),
                                        ("from (5, 5) to (110, 80) in 5 minutes", "minutes"),
                                        ("from (5, 5) to (110, 80) near the harbour", "harbour")])
def test_unread_via_avoid_or_clause_is_refused_naming_it(twin, text, names):
    with pytest.raises(CTMapError) as e:
        parse_query(text, twin)
    assert names in e.value.message


def test_filler_is_ignored_with_a_note(twin):
    r = parse_query("Plan a path from [20, 58] to [22, 39] for my XR headset, I need strong coverage.", twin)
    assert (r.start, r.end, r.objective) == ((20.0, 58.0), (22.0, 39.0), "inverse-signal")
    assert any("for my xr headset" in a.lower() and "ignored" in a for a in r.assumed)
    assert parse_query("from (5, 5) to (110, 80), thanks!", twin).objective == "inverse-signal"


@pytest.mark.parametrize("text,objective", [
    ("Navigate from point (9, 36) to point (35, 26) maximizing received signal strength", "inverse-signal"),
    ("from (5, 5) to (110, 80), I'm in a hurry", "shortest"),
    ("from (5, 5) to (110, 80), don't lose connection", "coverage"),
    ("from (5, 5) to (110, 80) where my phone works", "coverage"),
    ("from (5, 5) to (110, 80) with grat signal", "inverse-signal"),
    ("from (5, 5) to (110, 80), fewest dead spots", "coverage"),
])
def test_paraphrased_objectives(twin, text, objective):
    assert parse_query(text, twin).objective == objective


def test_without_the_model_cue_words_decide_and_generic_clauses_are_refused(twin, monkeypatch):
    monkeypatch.setenv("CTMAP_EMBEDDINGS", "0")
    assert meaning.embedder() is None
    assert parse_query("from (5, 5) to (110, 80), I'm in a hurry", twin).objective == "shortest"
    assert parse_query("from (5, 5) to (110, 80) maximizing received signal strength", twin).objective == "inverse-signal"
    with pytest.raises(NotUnderstood, match="single objective"):
        parse_query("from (5, 5) to (110, 80), with mobile data", twin)


def test_model_loads_offline_from_the_package():
    pytest.importorskip("wordllama")
    sims = meaning.similarities("do not lose the connection")
    assert sims is not None and max(sims, key=sims.get) == "coverage" and sims["coverage"] >= meaning.THRESHOLD


def test_negated_cue_needs_a_positive_objective(twin):
    r = parse_query("from (5, 5) to (110, 80), I'm in no hurry, just want good signal", twin)
    assert r.objective == "inverse-signal"
    with pytest.raises(NotUnderstood, match="should not be"):
        parse_query("from (5, 5) to (110, 80), no hurry", twin)


def test_request_json_has_via_and_avoid_lists(twin):
    res = ask(twin, "from (5, 5) to (110, 80)")
    assert res["request"]["via"] == [] and res["request"]["avoid"] == []


def test_cli_and_api_carry_via_and_avoid(twin, tmp_path):
    from fastapi.testclient import TestClient

    from ctmap.interfaces import api as api_mod

    d = twin.save(tmp_path / "twin")
    q = "shortest from Kamppi Chapel to the Old Market Hall via Kiasma avoiding the Ateneum"
    r = CliRunner().invoke(app, ["ask", str(d), q, "--json"])
    assert r.exit_code == 0, r.output
    doc = json.loads(r.stdout)
    assert doc["request"]["via"] == [list(lm(twin, "Kiasma"))]
    assert [a["name"] for a in doc["request"]["avoid"]] == ["Ateneum Art Museum"]
    assert "avoids Ateneum Art Museum as asked" in doc["answer"]
    with TestClient(api_mod.create_app(twin=twin)) as c:
        a = c.post("/api/ask", json={"query": q})
    assert a.status_code == 200, a.text
    body = a.json()
    assert body["request"]["via"] == doc["request"]["via"] and body["route"]["path"] == doc["route"]["path"]


# ------------------------------------------------------------------ one place, one landmark
def _lm(name, xy, aliases=(), kind="building"):
    return Landmark(name, kind, xy, xy, list(aliases))


def test_same_place_is_merged_keeping_every_alias():
    lms = [_lm("Helsingin päärautatieasema", (152, 492), ["Helsinki Central Railway Station", "the station"]),
           _lm("Helsinki", (199, 457), ["Helsinki railway station", "Helsingin päärautatieasema"], "train_station"),
           _lm("Fazer Café", (217, 140)), _lm("fazer cafe", (209, 276)),  # 136 m apart: two cafés
           _lm("Kiosk", (0, 0), ["the station"]), _lm("Other", (10, 10), ["the station"])]  # generic aliases only
    out = merge_landmarks(lms)
    assert [x.name for x in out] == ["Helsingin päärautatieasema", "Fazer Café", "fazer cafe", "Kiosk", "Other"]
    assert out[0].aliases == ["Helsinki Central Railway Station", "the station", "Helsinki", "Helsinki railway station"]
    assert out[0].position_m == (152, 492)
    assert MERGE_RADIUS_M < 136


def test_node_inside_its_building_is_merged_at_any_distance():
    big = Polygon([(0, 0), (300, 0), (300, 200), (0, 200)])
    lms = [_lm("Station", (20, 20)), _lm("Rail node", (250, 150), ["Station"], "train_station")]
    assert len(merge_landmarks(lms)) == 2
    assert len(merge_landmarks(lms, footprints=[big, None])) == 1


def test_loaded_twin_merges_and_the_name_is_no_longer_ambiguous(tmp_path):
    t = landmark_twin()
    t.landmarks.append(Landmark("Helsinki Central", "train_station", (33, 33), t.landmarks[-7].cell_m,
                                ["Central Railway Station"]))
    with pytest.raises(NotUnderstood, match="several places"):
        parse_query("from central railway station to Kiasma", t)
    loaded = Twin.load(t.save(tmp_path / "t"))
    assert len(loaded.landmarks) == len(t.landmarks) - 1
    r = parse_query("from central railway station to Kiasma", loaded)
    assert r.landmarks["start"] == "Central Railway Station"


def test_random_text_never_crashes_the_reader(twin):
    """Any string, or any mix of the reader's own words: a request or a CTMapError, never another exception."""
    from hypothesis import HealthCheck, given, settings
    from hypothesis import strategies as st

    words = st.sampled_from(["from", "to", "via", "avoid", "avoiding", "not", "through", "passing", "by", "then",
                             "keep", "away", "and", "(40, 60)", "(62,41)", "60.168441, 24.939486", "Kiasma", "the",
                             "station", "Ateneum", "for", "my", "xr", "headset", "hurry", "don't", "lose",
                             "connection", "fewest", "dead", "spots", "-90", "dBm", "20%", "longer", "->", "minimum",
                             "building", "cinema", ",", ".", "!", "?", "thanks", "signal", "matters", "no", "quick"])
    texts = st.one_of(st.text(max_size=100), st.lists(words, max_size=16).map(" ".join))

    @settings(max_examples=300, deadline=None, suppress_health_check=list(HealthCheck))
    @given(texts)
    def run(text):
        try:
            r = parse_query(text, twin)
        except CTMapError as e:
            assert e.message
            return
        assert r.start != r.end and all(len(p) == 2 for p in r.via)
        assert all(len(a["polygon"]) >= 3 for a in r.avoid)

    run()
