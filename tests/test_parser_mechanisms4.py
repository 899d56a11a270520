"""Mechanisms of the offline reader added on branch reader8 (issue #20) for held-out set 10's failure families,
each with a near miss that must still refuse (or keep the reading the existing policy gives).

- the device's battery ("phone almost dead", "my battery is nearly flat") and the device described ("with a cheap
  phone") are asides (:data:`ctmap.semantic.roles.ASIDES`); a signal said to be dead is not;
- "I care most about ..." before words about signal or length is a preamble (:data:`ctmap.semantic.roles.REWRITES`);
- a detour cap with an article: "no more than a 10% detour over the shortest";
- "go by way of X" is a via point (not "go by" + "way of X");
- the weakest point written with a hyphen or a colon: "the worst-signal spot is the least bad", "the
  weakest-signal moment of the walk: make it as good as it can be" (widest);
- "stopping first at A and then at B": two ordered via points (the stop's "at" repeated after "and then").
"""

import pytest

from parser_eval import helsinki_reader_twin
from parser_eval import read_request as _read


@pytest.fixture(scope="module")
def twin():
    return helsinki_reader_twin()


PTS = "route from (150, 60) to (500, 520)"


def test_battery_is_an_aside_and_an_explicit_ask_wins(twin):
    # h10-011: the phone's battery says nothing about the signal; "the best signal" is the ask
    got = _read(twin, f"\U0001f4f1\U0001f50b phone almost dead \u2014 {PTS} with the best signal please")
    assert got.get("objective") == "inverse-signal", got
    for aside in ("my battery is nearly flat", "my phone's battery is dying", "phone is almost dead"):
        assert _read(twin, f"{aside}, {PTS} with the shortest route")["objective"] == "shortest", aside
    # without the aside the same ask reads the same (an independent reference for the aside's reading)
    assert _read(twin, f"{PTS} with the best signal please")["objective"] == "inverse-signal"


def test_dead_signal_is_not_a_battery_aside(twin):
    # near miss: a signal said to be dead is a signal cue; the existing policy reads it as coverage, ask or not
    assert _read(twin, f"my signal is always dead here, {PTS}")["objective"] == "coverage"
    assert _read(twin, f"my signal is always dead here, {PTS} with the best signal please")["objective"] == "coverage"


def test_device_description_is_an_aside(twin):
    got = _read(twin, "hey there \U0001f44b I'm a tourist with a cheap phone; walk me from the train station to Hotell "
                      "Torni, balancing distance and reception")
    assert got.get("objective") == "balanced", got
    assert got["landmarks"] == {"start": "Helsingin päärautatieasema", "end": "Hotelli Torni"}
    assert _read(twin, "Forum to Kappeli, I'm on my old phone, shortest")["objective"] == "shortest"
    # near miss: "cheap" of the route is no aside
    assert "'cheap' is not something" in _read(twin, "Forum to Kappeli, with a cheap route").get("refused", "")


@pytest.mark.parametrize("tail,detour", [
    ("no more than a 10% detour over the shortest", 0.10),
    ("at most a 40 % detour over the shortest", 0.40),
    ("up to a 25% detour", 0.25),
])
def test_detour_cap_with_an_article(twin, tail, detour):
    got = _read(twin, f"Forum to Kappeli, strongest signal, {tail}")
    assert got.get("detour") == pytest.approx(detour), got


def test_detour_cap_near_miss(twin):
    assert "no more than a banana" in _read(twin, "Forum to Kappeli, no more than a banana over the shortest")["refused"]


def test_go_by_way_of_is_a_via_point(twin):
    got = _read(twin, "from Hotelli Torni to Kansalliskirjasto, go by way of (400, 200) and keep clear of "
                      "Kolmensepänaukio, shortest")
    assert got.get("via") == [(400.0, 200.0)] and got["avoid"] == ["Kolmensepänaukio"], got
    assert _read(twin, "Forum to Kappeli, walking by way of Stockmann")["via"] == [_read(twin, "Forum to Kappeli via Stockmann")["via"][0]]
    assert "'the unicorn' is not a point" in _read(twin, "Forum to Kappeli, go by way of the unicorn")["refused"]


@pytest.mark.parametrize("q", [
    "Hotel Kämp to Scandic Kaisaniemi, find the route whose worst-signal spot is the least bad",
    "[350, 300] to [90, 90], I care most about the weakest-signal moment of the walk: make it as good as it can be",
    "Forum to Kappeli, the lowest-signal stretch should be as strong as possible",
])
def test_widest_with_hyphen_or_colon(twin, q):
    assert _read(twin, q).get("objective") == "widest", _read(twin, q)


@pytest.mark.parametrize("q,named", [
    ("Forum to Kappeli, the worst-signal spot should be avoided", "worst"),
    ("Forum to Kappeli, I care most about Stockmann", "i care most about"),  # no signal or length word: no preamble
])
def test_widest_and_preamble_near_misses_refuse(twin, q, named):
    assert named in _read(twin, q).get("refused", "").lower(), _read(twin, q)


def test_preamble_before_an_objective(twin):
    assert _read(twin, "Forum to Kappeli, what I care about most is a strong signal")["objective"] == "inverse-signal"
    assert _read(twin, "Forum to Kappeli, I care most about the shortest distance")["objective"] == "shortest"


def test_two_ordered_stops(twin):
    got = _read(twin, "from the bus station to Hotel Kämp, stopping first at Kolme seppää and then at Stockmann, best signal")
    ref = _read(twin, "from the bus station to Hotel Kämp via Kolme seppää and Stockmann, best signal")
    assert got.get("objective") == "inverse-signal" and len(got["via"]) == 2 and got["via"] == ref["via"], (got, ref)
    # the order as written
    rev = _read(twin, "from the bus station to Hotel Kämp, stopping first at Stockmann and then at Kolme seppää, best signal")
    assert rev["via"] == ref["via"][::-1]
    # near miss: the repeated "at" before no place still refuses, naming it
    assert "'noon' is not a point" in _read(twin, "from the bus station to Hotel Kämp, stopping first at Kolme seppää "
                                                  "and then at noon, best signal")["refused"]
