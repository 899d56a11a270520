"""Mechanisms of the offline reader added for development set 8's failure families (issue #20, reader9),
each with a near miss that must still refuse (or keep the reading the existing policy gives).

- a detour limit said as what not to exceed: "don't make it more than twice as long as the shortest route"
  (and "no more than twice as long as the shortest route", whose reference was left over before);
  a multiplier and a length word no table read ("more than twice as long") now refuse instead of being ignored;
- floors: "the stream can't take anything less than -88 dBm", "no point weaker than -95 dBm";
- a reason beside an explicit signal objective ("the best connection? I'll be on a video call for the whole
  walk") is the reason, not the coverage objective;
- a place followed by a clause ("demo at Think Corner and I'm walking over from ..."), and no shorter name
  inside a name that matched;
- the two objectives compared: "between shortest and best-signal", "something in between", "distance vs reception";
- "skip anything without coverage" (coverage), "the original paper's method" (paper), "minimum-distance" (shortest),
  "no <a place's whole name>" as its own clause (avoid), "streaming to my hearing aids" (no destination),
  "searching for signal drains it" (an aside), "without walking much further" (soft length), "highest minimum dBm"
  (widest), "the weakest point" beside the widest objective;
- a refusal quotes the place as written ("Linnanmäki", not 'linnanmaki please').
"""

import pytest

from parser_eval import helsinki_reader_twin
from parser_eval import read_request as _read


@pytest.fixture(scope="module")
def twin():
    return helsinki_reader_twin()


A = "best connection from Postitalo to Hotel Kämp"


@pytest.mark.parametrize("tail,detour", [
    ("no more than twice as long as the shortest route", 1.0),
    ("but don't make it more than twice as long as the shortest route", 1.0),
    ("don't make it more than 1.5 times as long as the shortest", 0.5),
    ("it shouldn't be more than twice as long", 1.0),
])
def test_detour_limit_as_what_not_to_exceed(twin, tail, detour):
    got = _read(twin, f"{A}, {tail}")
    assert got.get("objective") == "inverse-signal" and got["detour"] == pytest.approx(detour), got


@pytest.mark.parametrize("tail", ["more than twice as long", "at least double the length"])
def test_unread_multiplier_of_length_refuses(twin, tail):
    # before, "more than twice as long" was ignored as filler: a limit dropped without a word
    assert "detour limit" in _read(twin, f"from Postitalo to Hotel Kämp, {tail}").get("refused", ""), tail


@pytest.mark.parametrize("q,floor", [
    ("I'm guiding someone wearing a VR headset and the stream can't take anything less than -88 dBm. "
     "Route from Kaisa-talo to Svenska Teatern please.", -88.0),
    ("route from 60.1695, 24.9432 to Porthania with no point weaker than -95 dBm", -95.0),
    ("from Porthania to Forum, the headset won't cope with signal under -90 dBm", -90.0),
])
def test_floors_in_new_words(twin, q, floor):
    got = _read(twin, q)
    assert got.get("objective") == "coverage" and got["threshold"] == floor, got


def test_floor_near_miss_without_unit_refuses(twin):
    assert "refused" in _read(twin, "from Porthania to Forum, the stream can't take anything less than 88")


def test_a_reason_beside_an_explicit_signal_ask(twin):
    got = _read(twin, "To Ateneum from Hotelli Torni: which way has the best connection? I'll be on a video call for the whole walk.")
    assert got.get("objective") == "inverse-signal", got
    # alone, the same reason still reads as coverage (the existing policy: connected all the way)
    assert _read(twin, "To Ateneum from Hotelli Torni, I'll be on a video call for the whole walk")["objective"] == "coverage"


def test_place_then_a_clause(twin):
    got = _read(twin, "XR headset demo at Think Corner and I'm walking over from the bus station. route with the "
                      "strongest signal, no more than 20% longer than the shortest one")
    assert got.get("landmarks") == {"end": "Think Corner", "start": "Linja-autoasema"} or \
        got.get("landmarks", {}).get("end") == "Think Corner", got
    assert got["detour"] == pytest.approx(0.2)
    # near miss: a word that is only part of two names is still ambiguous when it stands alone
    assert "several places" in _read(twin, "from Forum to Think, shortest").get("refused", "")


@pytest.mark.parametrize("q", [
    "Something balanced pls between length and connectivity - Kansallisteatteri to Hotel Finn",
    "middle ground between shortest and best-signal, from x=100,y=100 to x=600,y=550",
    "a compromise: not the shortest, not the strongest signal, something in between. Hotel Kämp to Elielinaukio.",
    "balanced (distance vs reception) from 60.1676, 24.9412 to Metsätalo",
])
def test_two_objectives_compared_read_as_balanced(twin, q):
    assert _read(twin, q).get("objective") == "balanced", _read(twin, q)


def test_between_places_still_reads_places(twin):
    got = _read(twin, "between Forum and Kappeli, strongest signal")
    assert got.get("landmarks") == {"start": "Forum", "end": "Kappeli"}, got


@pytest.mark.parametrize("q,want", [
    ("walking to Topelia from Forum, skip anything without coverage", {"objective": "coverage"}),
    ("Can you compute the route with the original paper's method? From Forum to Kappeli.", {"objective": "paper"}),
    ("Just the minimum-distance route from Forum to Kappeli, I don't need signal.", {"objective": "shortest"}),
    ("I need at least -89 dBm for streaming to my hearing aids, Sokos to Kinopalatsi", {"threshold": -89.0}),
    ("my battery is at 5% and searching for signal drains it even faster, so give me the best-reception path "
     "from Pörssitalo to Forum", {"objective": "inverse-signal"}),
    ("give me a balanced route, decent signal without walking much further: Kaisa-talo to Svenska Teatern",
     {"objective": "balanced"}),
    ("highest minimum dBm along the route, Kansallisteatteri to Espan lava", {"objective": "widest"}),
    ("My headset stutters at the weakest point of a route, so I need the path whose worst signal is as high as "
     "possible: from Kaisa-talo to Svenska Teatern", {"objective": "widest"}),
])
def test_new_phrasings(twin, q, want):
    got = _read(twin, q)
    assert {k: got.get(k) for k in want} == want, got


def test_no_and_a_whole_name_is_an_area_to_avoid(twin):
    got = _read(twin, "balanced pls. kaivotalo -> kappeli, no aleksanterinkatu")
    assert got.get("avoid") == ["Aleksanterinkatu"] and got["objective"] == "balanced", got
    # near misses: "no" before words that are no place keeps its old readings
    assert _read(twin, "kaivotalo -> kappeli, no dead zones")["objective"] == "coverage"
    assert "refused" in _read(twin, "kaivotalo -> kappeli, no hurry")
    assert "refused" in _read(twin, "kaivotalo -> kappeli, no aleksanteri street party")


@pytest.mark.parametrize("q,named", [
    ("Forum to Kappeli, the weakest route", "weakest"),  # no widest objective: the weakest route is not planned
    ("Forum to Kappeli, streaming to Stockmann", "stockmann"),  # no possessive: 'to' may still be a destination
    ("route from the station to Linnanmäki pls", "Linnanmäki"),
])
def test_near_misses_refuse_naming_it(twin, q, named):
    got = _read(twin, q)
    assert named.lower() in got.get("refused", "").lower(), got


def test_refusal_quotes_the_spelling_as_written(twin):
    msg = _read(twin, "route from the station to Linnanmäki pls")["refused"]
    assert "'Linnanmäki'" in msg and "please" not in msg.split("known place")[0], msg
