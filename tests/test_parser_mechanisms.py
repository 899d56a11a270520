"""The reader's general mechanisms added for held-out set 7 and development set 5 (issue #20), each on
phrasings of its own (in no set), with a near miss that must refuse rather than guess: the widest
objective in general words, fractions and negated detour limits, degrees-minutes-seconds, back arrows and
names joined by a hyphen, errands on the way, a negated objective beside one asked, and the two rules that
keep a name from being guessed (a part of a name typed as common words, a street's name)."""

import re

import pytest

from ctmap.errors import NotUnderstood
from ctmap.semantic.parser import parse_query
from parser_eval import helsinki_reader_twin


@pytest.fixture(scope="module")
def twin():
    return helsinki_reader_twin()


def _read(twin, text):
    r = parse_query(text, twin)
    return r.start, r.end, r.objective, r.max_detour, r.via, sorted({a["name"] for a in r.avoid})


@pytest.mark.parametrize("text", [
    "Sokos to Forum, the poorest reception along the way should be as good as it can be",
    "Sokos to Forum, raise the lowest signal level",
    "Sokos to Forum where the weakest stretch is least bad",
    "Sokos to Forum, keep the min signal on the route high",
])
def test_the_widest_objective_in_general_words(twin, text):
    assert parse_query(text, twin).objective == "widest"


@pytest.mark.parametrize("text", ["Sokos to Forum, the worst signal", "Sokos to Forum, lowest signal and best route"])
def test_a_minimum_word_without_one_for_raising_it_refuses(twin, text):
    with pytest.raises(NotUnderstood):
        parse_query(text, twin)


@pytest.mark.parametrize("text,detour", [
    ("Sokos to Forum, best signal, a tenth longer at most", 0.1),
    ("Sokos to Forum, best signal, I'd accept half again longer", 0.5),
    ("Sokos to Forum, best signal, we won't go more than 12% further", 0.12),
])
def test_fractions_and_negated_limits_are_detours(twin, text, detour):
    assert parse_query(text, twin).max_detour == pytest.approx(detour)


def test_degrees_minutes_seconds_are_the_decimal_point(twin):
    dms = parse_query("from 60°10'12\"N 24°56'24\"E to Kappeli", twin)
    dec = parse_query(f"from {60 + 10 / 60 + 12 / 3600:.7f}°N {24 + 56 / 60 + 24 / 3600:.7f}°E to Kappeli", twin)
    assert dms.start == pytest.approx(dec.start, abs=1e-6) and dms.end == dec.end


@pytest.mark.parametrize("text", ["Kappeli <- Sokos, shortest", "Sokos-Kappeli, shortest", "Leaving Sokos for Kappeli, shortest"])
def test_back_arrows_joined_names_and_leaving_for(twin, text):
    assert _read(twin, text) == _read(twin, "from Sokos to Kappeli, shortest")


def test_an_errand_on_the_way_is_a_via_point(twin):
    got = _read(twin, "Sokos to Kappeli, I must buy flowers at Stockmann on the way, shortest")
    assert got == _read(twin, "from Sokos to Kappeli via Stockmann, shortest")


def test_a_negated_objective_is_given_up_only_beside_one_asked(twin):
    assert parse_query("Sokos to Kappeli, not the quickest, the best reception", twin).objective == "inverse-signal"
    with pytest.raises(NotUnderstood):
        parse_query("Sokos to Kappeli, not the quickest", twin)


@pytest.mark.parametrize("text,word", [
    ("Kappeli to Forum, then walk up to Sokos", "wok up"),  # "up": a part of 'Wok Up' typed as a common word
    ("from Forum to Kappeli avoiding Mannerheimintie", "mannerheimintie"),  # the street, not its bike station
    ("from work to Forum, shortest", "wok up"),  # "work" is one edit from "wok"
    ("from Forum to my friends, best signal", "friends & brgrs"),  # a word of a restaurant's name
    ("from Forum to the arena", "tornin piha"),  # a kind of place read as a typo
    ("Forum to Kappeli, avoid places where the signal disappears", "pelastusarmeija"),  # "place" of worship
])
def test_common_words_and_street_names_are_not_guessed_as_places(twin, text, word):
    try:
        r = parse_query(text, twin)
    except NotUnderstood as e:
        assert word not in str(e).lower() or "not" in str(e).lower()
        return
    assert word not in " ".join(r.landmarks.values()).lower() and not r.avoid and not r.via


def test_the_whole_names_are_still_read(twin):
    assert parse_query("from Wok Up to Forum", twin).landmarks["start"] == "Wok Up"
    assert parse_query("from Friends & Brgrs to Forum", twin).landmarks["start"] == "Friends & Brgrs Helsinki"
    r = parse_query("from Mannerheimintie city bike station to Forum", twin)
    assert r.landmarks["start"] == "Mannerheimintie kaupunkipyöräasema"


@pytest.mark.parametrize("text,named", [
    ("from (100) to (200)", "(100)"),
    ("from [250, 250, 10] to Forum", "[250, 250, 10]"),
    ("from Forum to Kappeli avoiding Kappeli", "both the destination"),
    ("from Forum to Kappeli via Stockmann, avoid Stockmann", "both the via point"),
])
def test_malformed_points_and_contradictory_avoids_refuse_by_name(twin, text, named):
    with pytest.raises(NotUnderstood, match=re.escape(named)):
        parse_query(text, twin)


@pytest.mark.parametrize("text,objective", [
    ("Forum to Kappeli, it's urgent", "shortest"),
    ("Forum to Kappeli, the sooner the better", "shortest"),  # "better" is no wish for signal here
    ("Forum to Kappeli, gotta run", "shortest"),
    ("Forum to Kappeli, at no time should I lose signal", "coverage"),  # "no time": not a hurry
])
def test_urgency_in_other_words(twin, text, objective):
    assert parse_query(text, twin).objective == objective


def test_an_efficient_route_is_not_guessed(twin):
    with pytest.raises(NotUnderstood, match="efficient"):
        parse_query("Forum to Kappeli, the most efficient way", twin)


@pytest.mark.parametrize("text,objective", [
    ("Forum to Kappeli, decent signal the entire way", "coverage"),  # a good signal without a break
    ("Forum to Kappeli, the strongest signal the entire way", "inverse-signal"),  # the most signal
    ("Forum to Kappeli, avoid losing my connection", "coverage"),  # no area to avoid
    ("Forum to Kappeli, as much signal as possible", "inverse-signal"),
])
def test_signal_without_a_break_is_coverage(twin, text, objective):
    assert parse_query(text, twin).objective == objective


@pytest.mark.parametrize("text", [
    "Kappeli. Forum is where I start.",
    "from here (Forum) to Kappeli",
    "Kappeli via Ateneum from Forum",
    "I'm leaving from Forum. Going to Kappeli.",
    "Forum start, Kappeli end",
])
def test_endpoint_roles_in_other_shapes(twin, text):
    r = parse_query(text, twin)
    assert (r.landmarks["start"], r.landmarks["end"]) == ("Forum", "Kappeli")


def test_from_start_to_finish_is_all_the_way(twin):
    assert parse_query("Forum to Kappeli, keep the signal strong from start to finish", twin).objective == "coverage"


@pytest.mark.parametrize("text,detour", [
    ("Forum to Kappeli, best signal, max detour: 15%", 0.15),
    ("Forum to Kappeli, best signal, no more than twice as long", 1.0),
    ("Forum to Kappeli, best signal, within 1.2x of the shortest route", 0.2),
    ("Forum to Kappeli, best signal, not more than 1.5x longer than the shortest", 0.5),
])
def test_detour_limits_in_more_forms(twin, text, detour):
    assert parse_query(text, twin).max_detour == pytest.approx(detour)


def test_avoiding_weak_signal_below_a_level_is_a_floor(twin):
    r = parse_query("Forum to Kappeli, avoid anything below -90 dBm", twin)
    assert (r.objective, r.threshold_dbm, r.avoid) == ("coverage", -90.0, [])


@pytest.mark.parametrize("text,objective", [
    ("Forum to Kappeli, whatever works", "inverse-signal"),  # the default: "works" is of nothing here
    ("Forum to Kappeli, somewhere my phone works the whole way", "coverage"),
    ("Forum to Kappeli, I'm listening to a podcast", "inverse-signal"),  # "to a podcast": no destination
])
def test_asides_that_look_like_asks(twin, text, objective):
    r = parse_query(text, twin)
    assert (r.objective, r.landmarks["end"]) == (objective, "Kappeli")


def test_a_typo_of_a_name_that_longer_names_hold_names_the_short_one(twin):
    from ctmap.semantic.landmarks import match_landmark

    assert match_landmark("stokman", twin.landmarks).name == "Stockmann"  # not 'Stockmann Roof' / 'Stockmann Q-Park'
    assert match_landmark("stokman roof", twin.landmarks).name == "Stockmann Roof"
    with pytest.raises(NotUnderstood, match="several places"):  # two places of one name stay ambiguous
        parse_query("from Pupu to Forum", twin)
