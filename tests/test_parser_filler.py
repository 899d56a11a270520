"""What the reader ignores and what it still refuses (issue #20): filler that names nothing, asides,
devices, describers; and phrase families for objectives, floors, detours, lat/lon and via lists.
Expected readings are written out by hand (an independent reference), on the Helsinki landmarks."""

import pytest

from ctmap.errors import NotUnderstood
from ctmap.semantic.parser import parse_query
from parser_eval import helsinki_reader_twin


@pytest.fixture(scope="module")
def twin():
    return helsinki_reader_twin()


@pytest.mark.parametrize("text,objective", [
    ("from Forum to Carlton with the best bars on my phone", "inverse-signal"),  # "on my phone": a device
    ("from Forum to Carlton, where my phone has the strongest signal", "inverse-signal"),
    ("can you real quick find me the best signal route from Forum to Carlton", "inverse-signal"),  # an aside, not speed
    ("from Forum to Carlton, I'm meeting a friend there, good coverage", "inverse-signal"),  # "a friend": no name
    ("from Forum to Carlton, my smartwatch needs signal, thank you", "inverse-signal"),
    ("from Forum to Carlton and keep my stream from buffering", "inverse-signal"),  # "from buffering": no start
    ("from Forum to Carlton that keeps my video call from dropping", "coverage"),
    ("from Forum to Carlton, keep my bars up", "coverage"),
    ("from Forum to Carlton, I want the weakest point as strong as possible", "widest"),
    ("from Forum to Carlton, keeps the weakest signal as high as possible", "widest"),
    ("from Forum to Carlton, balance distance and signal", "balanced"),
    ("from Forum to Carlton, balancing length against reception", "balanced"),
    ("from Forum to Carlton, minimise the time spent without signal", "coverage"),
    ("from Forum to Carlton, good signal but not a big detour", "balanced"),
    ("from Forum to Carlton at night", "inverse-signal"),  # a time of day names nothing
    ("go to Carlton, I'm at Forum right now", "inverse-signal"),
])
def test_filler_and_phrase_families(twin, text, objective):
    r = parse_query(text, twin)
    assert r.objective == objective and r.landmarks == {"start": "Forum", "end": "Carlton"}


@pytest.mark.parametrize("text,names", [
    ("from Forum to Carlton, the closest route", "closest"),  # a ranking CTMap does not plan for: never the default
    ("from Forum to Carlton, the easiest way", "easiest"),
    ("from Forum to Carlton, a quieter way", "quieter"),
    ("from Forum to Carlton, more signal less walking", "more signal less walking"),  # two asks: never one picked
    ("from Forum to Carlton, no zorbs please", "zorbs"),  # a negated unknown says what to leave out
    ("from Forum to Carlton, I want to see the sea", "sea"),
    ("from Forum to Carlton, go by the water", "water"),  # not "Water Nymphs" by one common word
    ("from (10, 10) to (200, 200) above -85", "-85"),  # no unit, no signal word
    ("from Forum to Carlton, keep the signal above -20", "-20"),  # not a plausible level without its unit
    ("that passes by Ateneum, from Stockmann", "missing"),
])
def test_what_still_refuses(twin, text, names):
    with pytest.raises(NotUnderstood) as e:
        parse_query(text, twin)
    assert names in e.value.message


def test_a_word_shared_by_many_names_is_still_a_place_when_it_is_a_whole_name(twin):
    # "ateneum" is in four names (Ateneum Bistro, ...) but is the whole name of Ateneum: a via point, not filler
    r = parse_query("Find a path from Stockmann to Postitalo that passes by Ateneum", twin)
    assert len(r.via) == 1


def test_floors_detours_and_points_in_other_forms(twin):
    assert parse_query("from Forum to Carlton, keep the signal above -85", twin).threshold_dbm == -85.0
    assert parse_query("from Forum to Carlton, best signal, no more than 1.3x the distance", twin).max_detour == pytest.approx(0.3)
    assert parse_query("from Forum to Carlton, good coverage, I'm ok with 10% more walking", twin).max_detour == pytest.approx(0.1)
    a = parse_query("from 60.1700°, 24.9440° to Forum", twin).start
    b = parse_query("from lat 60.17 lon 24.944 to Forum", twin).start
    c = parse_query("from 24.9440°, 60.1700° to Forum", twin).start  # the order that lies on the map
    assert a == pytest.approx(b) and c == pytest.approx(b)


def test_via_and_avoid_lists_with_commas(twin):
    r = parse_query("from Forum to Carlton, avoid Stockmann, Kappeli and Sokos", twin)
    assert [a["name"] for a in r.avoid] == ["Stockmann", "Kappeli", "Sokos"]
    r = parse_query("from Forum to Carlton via Stockmann, Kappeli and Sokos, fastest", twin)
    assert len(r.via) == 3 and r.objective == "shortest"


def test_words_in_the_names_order_win_over_the_same_words_reordered(twin):
    # "Helsinki University main building" (the building) vs "Main Building Helsinki University" (its restaurant)
    r = parse_query("from the University main building to Forum", twin)
    assert r.landmarks["start"] == "Helsingin yliopiston päärakennus"


def test_a_hyphenated_name_is_found_by_its_first_word(twin):
    # "Kaisa-talo" holds the word "kaisa": not the pub Kaisla one letter away
    assert parse_query("from the Kaisa building to Forum", twin).landmarks["start"] == "Kaisa-talo"


@pytest.mark.parametrize("text", ["Forum > Carlton", "I'm standing at Forum, take me to Carlton"])
def test_more_endpoint_forms(twin, text):
    assert parse_query(text, twin).landmarks == {"start": "Forum", "end": "Carlton"}


def test_one_number_in_brackets_is_no_point(twin):
    # "(100)" was read as the point (10, 0): the two numbers of a point must be apart
    with pytest.raises(NotUnderstood):
        parse_query("from (100) to (200, 200)", twin)
    assert parse_query("from (x=1,y=2) to (3;4)", twin).start == (1.0, 2.0)


@pytest.mark.parametrize("text,detour", [("from Forum to Carlton, a detour of 20% at most", 0.2),
                                         ("from Forum to Carlton, 20% max detour", 0.2),
                                         ("from Forum to Carlton, don't go more than 20% out of the way", 0.2),
                                         ("from Forum to Carlton, within 20% of the shortest", 0.2)])
def test_detour_forms(twin, text, detour):
    assert parse_query(text, twin).max_detour == pytest.approx(detour)


@pytest.mark.parametrize("text,names", [("from Forum to Carlton, within 120% of the shortest", "120%"),
                                        ("from Forum to Carlton, I hate good signal", "hate"),
                                        ("from Forum to Carlton, under cover", "cover")])
def test_ambiguous_limits_and_dislikes_refuse(twin, text, names):
    with pytest.raises(NotUnderstood) as e:
        parse_query(text, twin)
    assert names in e.value.message


@pytest.mark.parametrize("text,objective", [
    ("from Forum to Carlton, equally weight distance and coverage", "balanced"),  # never the shortest by "distance"
    ("from Forum to Carlton, balanced route between length and signal", "balanced"),
    ("from Forum to Carlton, good signal without going too far out of the way", "balanced"),
    ("from Forum to Carlton, maximin signal", "widest"),
    ("from Forum to Carlton, consistent signal", "coverage"),
    ("from Forum to Carlton, avoid black spots", "coverage"),
    ("from Forum to Carlton, avoid no-coverage zones", "coverage"),
    ("from Forum to Carlton, good 4G", "inverse-signal"),
    ("from Forum to Carlton using the method from the paper", "paper"),
])
def test_more_objective_families(twin, text, objective):
    r = parse_query(text, twin)
    assert r.objective == objective and r.landmarks == {"start": "Forum", "end": "Carlton"}


@pytest.mark.parametrize("text,via,avoid", [
    ("from Forum to Carlton, visit Stockmann on the way", 1, []),
    ("from Forum to Carlton including Stockmann", 1, []),
    ("from Forum to Carlton, I need to pass Stockmann", 1, []),
    ("from Forum to Carlton, exclude Stockmann", 0, ["Stockmann"]),
    ("from Forum to Carlton, circumvent Stockmann", 0, ["Stockmann"]),
    ("I'm visiting Helsinki for the first time, from Forum to Carlton", None, None),  # context, no via point: refused
])
def test_more_via_and_avoid_words(twin, text, via, avoid):
    if via is None:
        with pytest.raises(NotUnderstood):
            parse_query(text, twin)
        return
    r = parse_query(text, twin)
    assert len(r.via) == via and [a["name"] for a in r.avoid] == avoid


def test_both_of_nothing_refuses_and_a_swapped_one_word_name_is_found(twin):
    with pytest.raises(NotUnderstood) as e:
        parse_query("from Forum to Carlton, a bit of both", twin)
    assert "both" in e.value.message
    assert parse_query("from Porthaina to Forum", twin).landmarks["start"] == "Porthania"


def test_filler_words_that_together_ask_for_signal_all_the_way_are_read(twin):
    # each word of "keeping 5G the whole way" is filler; together they ask for coverage
    assert parse_query("Can I walk from Hotel Finn to Forum keeping 5G the whole way?", twin).objective == "coverage"
    assert parse_query("from Hotel Finn to Forum, with signal", twin).objective == "inverse-signal"  # the default, as before


@pytest.mark.parametrize("text,names", [("from Forum to Hotel Finn, flat route please", "flat route"),
                                        ("from Forum to Hotel Finn, the green way", "green way")])
def test_an_unknown_kind_of_route_refuses(twin, text, names):
    with pytest.raises(NotUnderstood) as e:
        parse_query(text, twin)
    assert names in e.value.message


@pytest.mark.parametrize("text,objective", [
    ("Route: Forum -> Carlton, objective: coverage", "coverage"),  # an objective by its own name
    ("from Forum to Carlton, mode=widest", "widest"),
    ("Starting point Forum, end point Carlton", "inverse-signal"),
    ("Hi, quick one: Forum to Carlton, good signal", "inverse-signal"),  # an aside, not speed
    ("from Forum to Carlton, time is of the essence", "shortest"),
    ("from Forum to Carlton this afternoon", "inverse-signal"),
    ("I don't know the way, from Forum to Carlton please", "inverse-signal"),
])
def test_named_objectives_endpoints_and_asides(twin, text, objective):
    r = parse_query(text, twin)
    assert r.objective == objective and r.landmarks == {"start": "Forum", "end": "Carlton"}


def test_losing_is_about_a_connection_only_with_one(twin):
    assert parse_query("from Forum to Carlton, I'm lost", twin).objective == "inverse-signal"  # the default: no cue
    assert parse_query("from Forum to Carlton, don't lose my connection", twin).objective == "coverage"
    assert parse_query("from Forum to Carlton, I'm on a zoom call, don't drop me", twin).objective == "coverage"
