"""The reader's rules for objectives in other words, preferences and streets (issue #20), on the
Helsinki landmarks: each rule read right, and its near misses refused rather than guessed."""

import pytest

from ctmap.errors import NotUnderstood
from ctmap.semantic.parser import parse_query
from parser_eval import helsinki_reader_twin


@pytest.fixture(scope="module")
def twin():
    return helsinki_reader_twin()


@pytest.mark.parametrize("text,objective", [
    ("from Kappeli to Sokos, strongest signal but not too long", "balanced"),
    ("from Kappeli to Sokos, without a big detour, strong reception", "balanced"),
    ("from Kappeli to Sokos, shortest but not too long", "shortest"),
    ("from Kappeli to Sokos, both short and with good signal", "balanced"),
    ("from Kappeli to Sokos, a mix of short and well covered", "balanced"),
    ("from Kappeli to Sokos, I prefer good signal over speed", "inverse-signal"),
    ("from Kappeli to Sokos, the bottleneck signal should be as high as possible", "widest"),
    ("from Kappeli to Sokos, the weakest point should be as strong as possible", "widest"),
    ("from Kappeli to Sokos, I need solid bars the whole walk", "coverage"),
    ("from Kappeli to Sokos, there must be coverage at every step", "coverage"),
    ("take the best-covered streets from Kappeli to Sokos", "inverse-signal"),
    ("from Kappeli to Sokos, I want to stream video the whole way", "coverage"),
    ("from Kappeli to Sokos, avoid areas without coverage", "coverage"),
    ("from Kappeli to Sokos, strongest average signal", "inverse-signal"),
    ("from Kappeli to Sokos, compromise between speed and coverage", "balanced"),
    ("from Kappeli to Sokos, a balance of signal and distance", "balanced"),
    ("from Kappeli to Sokos, don't enter the park, best signal", "inverse-signal"),
])
def test_objectives_in_other_words(twin, text, objective):
    assert parse_query(text, twin).objective == objective


def test_a_detour_limit_given_with_a_soft_length_is_the_limit(twin):
    r = parse_query("from Kappeli to Sokos with good signal, a small detour of at most 10% is fine", twin)
    assert r.objective == "inverse-signal" and r.max_detour == pytest.approx(0.1)


@pytest.mark.parametrize("text,names", [
    ("from Kappeli to Sokos, not too long please", "not too long"),
    ("from Kappeli to Sokos, take the busy streets", "busy streets"),
    ("from Kappeli to Sokos along quiet streets", "quiet"),
    ("from Kappeli to Sokos, I prefer the shortest route over good signal", "at once"),  # only speed-like words are given up
    # two unmoderated asks: not the shortest, not a guess ("quick but with decent signal", a moderated ask beside
    # another, is the balanced trade-off: tests/test_parser_mechanisms2.py)
    ("from Kappeli to Sokos, quick but with the strongest signal", "at once"),
])
def test_near_misses_are_refused_naming_them(twin, text, names):
    with pytest.raises(NotUnderstood) as e:
        parse_query(text, twin)
    assert names in e.value.message


@pytest.mark.parametrize("text", ["walk from Kappeli to Sokos along the streets", "from Kappeli to Sokos, stick to the streets",
                                  "from Kappeli to Sokos on the street network", "from Kappeli to Sokos, using the roads"])
def test_along_the_streets_keeps_to_the_network_or_says_there_is_none(twin, text):
    r = parse_query(text, twin)
    plain = parse_query("from Kappeli to Sokos", twin)
    assert plain.mode is None
    if getattr(twin, "has_network", False):
        assert r.mode == "network"
    else:  # a twin without streets: the same request, and a note that says so
        assert r == plain and any("no street network" in n for n in r.assumed)


def test_self_description_is_filler_but_a_place_in_it_is_not(twin):
    assert parse_query("from (12, 34) to (560, 78), I'm a tourist, thanks", twin).start == (12.0, 34.0)
    with pytest.raises(NotUnderstood):
        parse_query("from Kappeli to Sokos, I am a visitor from Tampere", twin)


@pytest.mark.parametrize("text", ["from Kappeli to Sokos, don't cut through the park",
                                  "from Kappeli to Sokos, never go straight through Esplanadi",
                                  "from Kappeli to Sokos, no shortcuts through the park"])
def test_a_negated_through_is_an_area_to_avoid_never_a_via_point(twin, text):
    r = parse_query(text, twin)
    assert r.via == [] and [a["name"] for a in r.avoid] == ["Esplanadinpuisto"]


@pytest.mark.parametrize("text,name", [("from the Hotel Torni to Kappeli", "Hotelli Torni"),
                                       ("from the Old Student House to Kappeli", "Vanha ylioppilastalo"),
                                       ("from the New Student House to Kappeli", "Uusi ylioppilastalo")])
def test_finnish_generic_words_match_their_english_form(twin, text, name):
    assert parse_query(text, twin).landmarks["start"] == name
    with pytest.raises(NotUnderstood, match="several places"):  # both student houses: ambiguous, named
        parse_query("from the student house to Kappeli", twin)


def test_a_latitude_longitude_off_the_map_is_refused_saying_how_far(twin):
    with pytest.raises(NotUnderstood, match=r"lat 61\.5 lon 23\.7.*lies 16\d\.\d km outside this map"):
        parse_query("from lat 61.5 lon 23.7 to Sokos", twin)
    assert parse_query("from lat 60.1685, lon 24.9415 to Sokos", twin).landmarks == {"end": "Sokos"}


@pytest.mark.parametrize("text,via", [("from Kaivotalo to Sokos, via the Kaivopiha courtyard", "Kaivopiha"),
                                      ("from Kaivotalo to Sokos, via the Esplanadi gardens", "Esplanadinpuisto")])
def test_an_area_named_with_a_word_of_its_kind(twin, text, via):
    lm = next(x for x in twin.landmarks if x.name == via)
    assert parse_query(text, twin).via == [lm.cell_m]


@pytest.mark.parametrize("text,threshold,detour", [
    ("from Kappeli to Sokos, signal must stay above -92 dBm", -92.0, None),
    ("from Kappeli to Sokos, RSS >= -90 dBm", -90.0, None),
    ("from Kappeli to Sokos, RSS \u2265 -90 dBm", -90.0, None),
    ("from Kappeli to Sokos, nothing under -95 dBm", -95.0, None),
    ("from Kappeli to Sokos, no more than 1.25 times as long as the shortest", None, 0.25),
    ("from Kappeli to Sokos, at most twice the shortest distance", None, 1.0),
    ("from Kappeli to Sokos, I can walk 20% more", None, 0.2),
    ("from Kappeli to Sokos, detour <= 15%", None, 0.15),
])
def test_constraints_in_other_words(twin, text, threshold, detour):
    r = parse_query(text, twin)
    assert r.threshold_dbm == threshold and (r.max_detour == pytest.approx(detour) if detour else r.max_detour is None)


def test_a_signal_floor_without_its_unit_is_refused_naming_it(twin):
    with pytest.raises(NotUnderstood, match="above -85"):
        parse_query("from Kappeli to Sokos, above -85", twin)


def test_a_pair_that_may_be_metres_or_a_latitude_longitude_on_the_map_is_refused(twin):
    with pytest.raises(NotUnderstood, match="could be metres or a latitude/longitude"):
        parse_query("from 60.169 24.944 to Kappeli", twin)
    assert parse_query("from (40.25, 60.50) to Kappeli", twin).start == (40.25, 60.5)  # not on the map as lat/lon
    lat = parse_query("from 60.1690,24.9440 to Kappeli", twin).start  # 4 decimals: a latitude/longitude
    assert lat == pytest.approx(tuple(float(v) for v in twin.wgs84_to_local([24.9440, 60.1690])))


@pytest.mark.parametrize("text,via,avoid", [
    ("from Kappeli to Sokos going past Forum and then Stockmann", ["Forum", "Stockmann"], []),
    ("from Kappeli to Sokos via Stockmann and avoid Forum", ["Stockmann"], ["Forum"]),
    ("from Kappeli to Sokos but go via Forum first", ["Forum"], []),
    ("from Kappeli to Sokos, stop by Stockmann on the way", ["Stockmann"], []),
])
def test_via_points_in_other_words(twin, text, via, avoid):
    r = parse_query(text, twin)
    cells = {lm.name: lm.cell_m for lm in twin.landmarks}
    assert r.via == [cells[n] for n in via] and [a["name"] for a in r.avoid] == avoid


@pytest.mark.parametrize("text,names", [
    ("route from Forum to Stockmann keeping the signal above -90 kg", "kg"),
    ("from Forum to Stockmann, signal above -85 mph", "mph"),
    ("from Forum to Stockmann keeping the signal above -90 xyz", "xyz"),
    ("from (800, 200) to Ateneum", "outside the map"),
    ("from Forum to (350, -40)", "outside the map"),
    ("Porthania to Hotel Finn on an e-scooter", "e-scooter"),
    ("from Forum to Stockmann by bicycle, strongest signal", "bicycle"),
])
def test_a_unit_after_a_floor_or_a_point_off_the_map_is_refused(twin, text, names):
    with pytest.raises(NotUnderstood, match=names):
        parse_query(text, twin)


def test_a_unitless_floor_before_ordinary_words_is_read(twin):
    for text in ("from Forum to Stockmann keeping the signal above -90 the whole way",
                 "from Forum to Stockmann, signal above -85 please", "from Forum to Stockmann, signal above -85, thanks"):
        r = parse_query(text, twin)
        assert r.objective == "coverage" and r.threshold_dbm in (-90.0, -85.0)
    r = parse_query("from (0, 0) to (700, 600)", twin)  # the map's corners are on it
    assert r.start == (0.0, 0.0) and r.end == (700.0, 600.0)
