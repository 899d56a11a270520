"""The reader's general mechanisms added on branch reader6 for held-out set 8 and development set 6 (issue #20),
each on phrasings of its own (in no set), with a near miss that must refuse rather than guess: two places read
in the order written, a moderated ask as a trade-off, the signal said never to get weak, risk to a link,
negation scoped to its part of a clause, length said not to matter, and the quantity forms of set 8."""

import pytest

from ctmap.errors import NotUnderstood
from ctmap.semantic.parser import parse_query
from parser_eval import helsinki_reader_twin


@pytest.fixture(scope="module")
def twin():
    return helsinki_reader_twin()


def _refuses(twin, text, word=None):
    with pytest.raises(NotUnderstood) as e:
        parse_query(text, twin)
    if word:
        assert word.lower() in str(e.value).lower()


# ---------------------------------------------------------------- two places, no role word
@pytest.mark.parametrize("text", ["Sokos Kinopalatsi quickest", "quickest walk Sokos Kinopalatsi", "Sokos, then Kinopalatsi, quickest"])
def test_two_places_without_a_role_word_are_read_in_the_order_written(twin, text):
    r, ref = parse_query(text, twin), parse_query("from Sokos to Kinopalatsi, quickest", twin)
    assert (r.start, r.end, r.objective) == (ref.start, ref.end, ref.objective)
    assert any("order written" in n for n in r.assumed)


@pytest.mark.parametrize("text,word", [
    ("Sokos Kinopalatsi Stockmann quickest", "sokos"),  # three places: which are the ends is not said
    ("Sokos or Kinopalatsi, quickest", "sokos"),      # a word between them that is no order
    ("Sokos near Kinopalatsi, quickest", "sokos"),
    ("Pupu Sokos quickest", "several"),               # a name that could mean two places
])
def test_no_positional_reading_beyond_two_places_in_order(twin, text, word):
    _refuses(twin, text, word)


def test_a_role_word_anywhere_keeps_the_role_words_reading(twin):
    r = parse_query("Sokos Kinopalatsi please", twin)
    assert r.landmarks == {"start": "Sokos", "end": "Kinopalatsi"}
    _refuses(twin, "Sokos Kinopalatsi", "sokos")  # the two names alone ask for nothing
    _refuses(twin, "Sokos Kinopalatsi, from Stockmann", "sokos")  # a role said: never read by position


# ---------------------------------------------------------------- a moderated ask beside another: a trade-off
@pytest.mark.parametrize("text", ["Sokos to Kinopalatsi, fairly quick yet well covered",
                                  "Sokos to Kinopalatsi: the quickest, as long as the reception is acceptable",
                                  "Sokos to Kinopalatsi, pretty direct with okay coverage"])
def test_a_moderated_ask_beside_a_second_one_is_balanced(twin, text):
    assert parse_query(text, twin).objective == "balanced"


def test_two_unmoderated_asks_still_refuse(twin):
    _refuses(twin, "Sokos to Kinopalatsi, the quickest and the best covered", "at once")


def test_a_moderated_ask_alone_is_that_objective(twin):
    assert parse_query("Sokos to Kinopalatsi, fairly quick", twin).objective == "shortest"


# ---------------------------------------------------------------- never weak, risk, dying
@pytest.mark.parametrize("text", ["Sokos to Kinopalatsi; the reception shouldn't get patchy",
                                  "Sokos to Kinopalatsi and I won't let my bars get low",
                                  "Sokos to Kinopalatsi, lowest risk for my video stream",
                                  "Sokos to Kinopalatsi without my call dying"])
def test_signal_never_weak_risk_and_dying_links_are_coverage(twin, text):
    assert parse_query(text, twin).objective == "coverage"


@pytest.mark.parametrize("text", ["Sokos to Kinopalatsi, the reception might get patchy",  # a remark, no ask
                                  "Sokos to Kinopalatsi, the least risky route"])         # risk of what: not said
def test_near_misses_of_coverage_refuse(twin, text):
    _refuses(twin, text)


def test_a_dying_battery_is_no_link(twin):
    r = parse_query("Sokos to Kinopalatsi, my battery is dying", twin)
    assert r.objective == "inverse-signal" and any("no objective named" in n for n in r.assumed)


# ---------------------------------------------------------------- negation scope, length not mattering
def test_a_negator_negates_only_its_own_part_of_the_clause(twin):
    r = parse_query("Sokos to Kinopalatsi, I'm late so don't bother with scenery", twin)
    assert r.objective == "shortest"
    _refuses(twin, "Sokos to Kinopalatsi, I'm not late", "should not be")  # negated, and nothing else asked


def test_length_said_not_to_matter_agrees_with_a_signal_objective(twin):
    assert parse_query("Sokos to Kinopalatsi, strongest signal, even if it's a lot longer", twin).objective == "inverse-signal"
    _refuses(twin, "Sokos to Kinopalatsi, even if it's a lot longer", "should not be")  # what to optimise is not said


# ---------------------------------------------------------------- set 8's quantity forms
def test_set8_quantity_forms(twin):
    r = parse_query("begin 40 m east and 70 m north from the grid origin, end at (300, 200)", twin)
    assert r.start == (40.0, 70.0) and r.end == (300.0, 200.0)
    r = parse_query("I'm at 300, 200. Take me to 40, 70.", twin)
    assert r.start == (300.0, 200.0) and r.end == (40.0, 70.0)
    r = parse_query("Sokos to Kinopalatsi, keep the least metres as possible under -97 dBm", twin)
    assert (r.objective, r.threshold_dbm) == ("coverage", -97.0)
    r = parse_query("Sokos to Kinopalatsi, skip any segment weaker than -93 dBm, and don't let it be more than 30% longer", twin)
    assert (r.objective, r.threshold_dbm, r.max_detour) == ("coverage", -93.0, pytest.approx(0.3))
    r = parse_query("Sokos to Kinopalatsi so the signal floor of the walk is as high as possible", twin)
    assert r.objective == "widest"
    r = parse_query("Sokos to Kinopalatsi, signal under -90 dBm is not acceptable", twin)
    assert r.threshold_dbm == -90.0
    r = parse_query("Sokos to Kinopalatsi with good reception, it shouldn't be too long", twin)
    assert r.objective == "balanced"


def test_a_query_cut_short_after_a_role_word_refuses(twin):
    _refuses(twin, "Sokos to Kinopalatsi via", "nothing after it")
    _refuses(twin, "from Sokos to", "destination")


def test_politeness_is_ignored_but_a_negated_unknown_ask_refuses(twin):
    r = parse_query("If you don't mind, Sokos to Kinopalatsi, shortest", twin)
    assert r.objective == "shortest"
    _refuses(twin, "Sokos to Kinopalatsi, shortest, not too much traffic", "traffic")


# ---------------------------------------------------------------- batch 2 of development set 6
def test_typos_of_role_words_are_corrected(twin):
    r = parse_query("quickest betwen Sokos and Kinopalatsi", twin)
    assert r.landmarks == {"start": "Sokos", "end": "Kinopalatsi"}
    assert any("'betwen' as 'between'" in n for n in r.assumed)
    _refuses(twin, "quickest betwen Sokos or Kinopalatsi")  # the typo read, the query still says no pair


def test_a_chain_with_then_each_time_has_via_points(twin):
    r = parse_query("Sokos then Forum then Kinopalatsi, quickest", twin)
    ref = parse_query("from Sokos via Forum to Kinopalatsi, quickest", twin)
    assert (r.start, r.via, r.end) == (ref.start, ref.via, ref.end)
    _refuses(twin, "Sokos, Forum, then Kinopalatsi, quickest")  # the order of the first two is not said


def test_works_best_is_the_strongest_signal_and_works_is_coverage(twin):
    assert parse_query("Sokos to Kinopalatsi along where the network performs best", twin).objective == "inverse-signal"
    assert parse_query("Sokos to Kinopalatsi where my phone works", twin).objective == "coverage"


def test_the_weakest_point_with_decent_signal_is_widest(twin):
    assert parse_query("Sokos to Kinopalatsi, the weakest stretch must still get good reception", twin).objective == "widest"
    _refuses(twin, "Sokos to Kinopalatsi, the weakest stretch", "weakest")  # what of it, is not said


# ---------------------------------------------------------------- batch 3 of development set 6
def test_how_long_asks_nothing_more_of_the_route(twin):
    r = parse_query("how far is it to Kinopalatsi from Sokos? quickest", twin)
    assert r.landmarks == {"start": "Sokos", "end": "Kinopalatsi"} and r.objective == "shortest"
    _refuses(twin, "Sokos to Kinopalatsi, a long walk", "long walk")  # a kind of route, not a question


def test_shortest_and_signal_with_a_detour_limit_is_the_signal_within_the_limit(twin):
    r = parse_query("Sokos to Kinopalatsi, fastest, though I can live with 15% more for stronger signal", twin)
    assert (r.objective, r.max_detour) == ("inverse-signal", pytest.approx(0.15))
    _refuses(twin, "Sokos to Kinopalatsi, fastest, at most 15% longer", "contradictory")  # no signal asked: no reading


def test_floors_said_with_never_be(twin):
    r = parse_query("Sokos to Kinopalatsi, reception must not go below -94 dBm", twin)
    assert (r.objective, r.threshold_dbm) == ("coverage", -94.0)
    r = parse_query("Sokos to Kinopalatsi, floor -94 dBm, and reduce the metres under that level", twin)
    assert (r.objective, r.threshold_dbm) == ("coverage", -94.0)
    assert parse_query("Sokos to Kinopalatsi with as little distance without coverage as possible", twin).objective == "coverage"


def test_length_not_mattering_beside_a_signal_ask_in_one_clause(twin):
    r = parse_query("Sokos to Kinopalatsi, I don't care about a longer route if the reception is great", twin)
    assert r.objective == "inverse-signal"
    _refuses(twin, "Sokos to Kinopalatsi, I don't care about a longer route if there is shade")  # the rest unread


def test_a_hurry_said_mildly_beside_signal_is_balanced(twin):
    assert parse_query("Sokos to Kinopalatsi with good signal, I'm a bit rushed though", twin).objective == "balanced"
    _refuses(twin, "Sokos to Kinopalatsi with the best signal, I'm in a hurry", "at once")


# ---------------------------------------------------------------- batch 4 of development set 6
def test_ish_is_a_moderated_ask(twin):
    assert parse_query("Sokos to Kinopalatsi, quick-ish with good reception", twin).objective == "balanced"
    assert parse_query("Sokos to Kinopalatsi, quickish", twin).objective == "shortest"
    _refuses(twin, "Sokos to Kinopalatsi, quickest with the best reception", "at once")


def test_near_the_shortest_with_signal_is_balanced(twin):
    assert parse_query("Sokos to Kinopalatsi, slightly longer is ok for decent bars", twin).objective == "balanced"
    assert parse_query("Sokos to Kinopalatsi, not the very shortest but well covered", twin).objective == "balanced"
    _refuses(twin, "Sokos to Kinopalatsi, not the very shortest")  # what else, is not said


def test_messaging_all_the_way_is_coverage(twin):
    assert parse_query("Sokos to Kinopalatsi, I need to keep chatting the whole walk", twin).objective == "coverage"


def test_a_destination_said_again_after_then_is_one_destination(twin):
    r = parse_query("Sokos to Kinopalatsi, call in at Forum first, then directly to Kinopalatsi", twin)
    assert r.landmarks == {"start": "Sokos", "end": "Kinopalatsi"} and len(r.via) == 1
    _refuses(twin, "Sokos to Kinopalatsi, to Forum", "more than one")  # another place, and no "then": never a guess


# ---------------------------------------------------------------- batch 5 of development set 6
def test_x_over_y_gives_y_up(twin):
    assert parse_query("Sokos to Kinopalatsi, distance over reception", twin).objective == "shortest"
    assert parse_query("Sokos to Kinopalatsi, coverage before speed", twin).objective == "inverse-signal"
    _refuses(twin, "Sokos to Kinopalatsi, speed over the bridge", "bridge")  # "over" a place: no preference


def test_detour_fractions_and_kept_detours(twin):
    assert parse_query("Sokos to Kinopalatsi, best signal, extra distance of up to a quarter", twin).max_detour == pytest.approx(0.25)
    assert parse_query("Sokos to Kinopalatsi, best signal, cap the detour at 35%", twin).max_detour == pytest.approx(0.35)


def test_a_superlative_pair_with_a_limit_is_still_contradictory(twin):
    _refuses(twin, "Sokos to Kinopalatsi, max reception and fastest, at most 10% longer", "contradictory")


def test_roughly_the_shortest_beside_dead_zones_is_balanced(twin):
    assert parse_query("Sokos to Kinopalatsi, nearly the quickest, dodging dead spots", twin).objective == "balanced"
    assert parse_query("Sokos to Kinopalatsi, dodging the worst dead zones", twin).objective == "coverage"


def test_a_floor_restated_beside_shortest_is_no_new_ask(twin):
    r = parse_query("Sokos to Kinopalatsi, quickest route that keeps the signal over -97 dBm", twin)
    assert (r.objective, r.threshold_dbm) == ("coverage", -97.0)


def test_a_meeting_at_a_place_is_the_destination_and_here_is_named(twin):
    r = parse_query("we have a reservation at Kinopalatsi, coming from Sokos", twin)
    assert r.landmarks == {"start": "Sokos", "end": "Kinopalatsi"}
    _refuses(twin, "from there to Kinopalatsi", "there")
    _refuses(twin, "we have a reservation at Kinopalatsi at 8pm, coming from Sokos", "8pm")  # a time: not planned for


# ---------------------------------------------------------------- batch 6 of development set 6
def test_pos_is_place_filler_and_smallest_is_a_minimum_word(twin):
    r = parse_query("from pt 120,80 to loc 300,200, maximise the smallest signal", twin)
    assert (r.start, r.end, r.objective) == ((120.0, 80.0), (300.0, 200.0), "widest")
    _refuses(twin, "from Sokos to Kinopalatsi, the smallest route", "smallest")  # smallest of what: not said


def test_a_call_at_the_same_time_is_no_via_point_and_it_dropping_is_the_link(twin):
    r = parse_query("Sokos to Kinopalatsi, I'm on a call at the same time, don't let it drop", twin)
    assert r.objective == "coverage" and r.via == []
    assert parse_query("Sokos to Kinopalatsi, call in at Forum", twin).via  # calling in at a place is a stop
    r = parse_query("Sokos to Kinopalatsi, whatever, if it works", twin)  # works of "it": no link named
    assert r.objective == "inverse-signal" and any("no objective named" in n for n in r.assumed)


def test_an_okay_signal_is_a_signal_ask_and_beside_fastest_a_trade_off(twin):
    assert parse_query("Sokos to Kinopalatsi, the fastest with ok reception", twin).objective == "balanced"
    assert parse_query("Sokos to Kinopalatsi, acceptable coverage", twin).objective == "inverse-signal"
    _refuses(twin, "Sokos to Kinopalatsi, ok, fastest and strongest signal", "at once")  # "ok," alone is no ask


# ---------------------------------------------------------------- batch 7 of development set 6
def test_a_doubled_letter_in_a_short_instruction_word_is_a_typo(twin):
    r = parse_query("Sokos to Kinopalatsi, avoiid Forum", twin)
    assert [a["name"] for a in r.avoid][:1] == ["Forum"]
    assert parse_query("Sokos to Kinopalatsi, signal unnder -90 dBm never allowed", twin).threshold_dbm == -90.0


def test_minimum_signal_beside_a_signal_ask_is_no_restatement(twin):
    _refuses(twin, "Sokos to Kinopalatsi, best signal, lowest signal")


def test_weakest_reading_anywhere_near_likely_to_and_nothing_too_long(twin):
    assert parse_query("Sokos to Kinopalatsi, the weakest reading as high as possible", twin).objective == "widest"
    r = parse_query("Sokos to Kinopalatsi, don't go anywhere near Forum", twin)
    assert [a["name"] for a in r.avoid][:1] == ["Forum"]
    assert parse_query("Sokos to Kinopalatsi where I'm unlikely to lose coverage", twin).objective == "coverage"
    assert parse_query("Sokos to Kinopalatsi, good reception, nothing too far", twin).objective == "balanced"
    _refuses(twin, "Sokos to Kinopalatsi, I'm likely to Forum")  # "likely to" a place reads nothing: no guess


# ---------------------------------------------------------------- batch 8 of development set 6
def test_a_lone_via_point_at_an_end_refuses(twin):
    _refuses(twin, "from Sokos to Kinopalatsi via Sokos", "itself")
    assert parse_query("Sokos -> Forum -> Sokos -> Kinopalatsi", twin).via  # passing the start again in a chain is a route


def test_staying_strong_is_continuity_and_the_dark_is_refused(twin):
    assert parse_query("Sokos to Kinopalatsi, I need the reception to remain solid", twin).objective == "coverage"
    assert parse_query("Sokos to Kinopalatsi, strong reception", twin).objective == "inverse-signal"
    _refuses(twin, "Sokos to Kinopalatsi, avoid unlit streets", "unlit")


# ---------------------------------------------------------------- batch 10 of development set 6
def test_the_parts_of_a_clause_read_apart_when_one_is_negated(twin):
    assert parse_query("Sokos to Kinopalatsi, coverage isn't a priority but distance is", twin).objective == "shortest"
    assert parse_query("Sokos to Kinopalatsi, no rush and no dead zones", twin).objective == "coverage"
    _refuses(twin, "Sokos to Kinopalatsi, not in a hurry and not bothered about signal")  # everything given up


def test_indifference_to_signal_is_given_up_beside_another_ask(twin):
    assert parse_query("Sokos to Kinopalatsi, not bothered about reception, fastest", twin).objective == "shortest"
    _refuses(twin, "Sokos to Kinopalatsi, not bothered about reception", "should not be")


def test_colloquial_forms_of_batch_10(twin):
    assert parse_query("Sokos to Kinopalatsi, the most coverage-friendly route", twin).objective == "inverse-signal"
    assert parse_query("Sokos to Kinopalatsi, no coverage blind spots", twin).objective == "coverage"
    assert parse_query("Sokos to Kinopalatsi, best signal, detour permitted up to 15%", twin).max_detour == pytest.approx(0.15)
    assert parse_query("Sokos to Kinopalatsi, good reception without walking for ages", twin).objective == "balanced"
    assert parse_query("Sokos to Kinopalatsi, mainly quick, a bit of signal", twin).objective == "balanced"
    assert parse_query("Sokos to Kinopalatsi, some signal", twin).objective == "inverse-signal"
    _refuses(twin, "Sokos to Kinopalatsi, then back again", "round trips")


# ---------------------------------------------------------------- batch 11 of development set 6
def test_a_pair_beside_a_latlon_that_would_be_one_off_the_map_refuses(twin):
    _refuses(twin, "from 60.1700, 24.9400 to 60.9, 24.5", "not on this map")
    r = parse_query("from 60.1700, 24.9400 to (61, 25)", twin)  # whole metres in brackets: a local point
    assert r.end == (61.0, 25.0)
    assert parse_query("from 61.5, 25.0 to (300, 200)", twin).start == (61.5, 25.0)  # no latitude/longitude beside it


def test_urgency_idioms_and_a_little_out_of_the_way(twin):
    assert parse_query("Sokos to Kinopalatsi, every minute matters", twin).objective == "shortest"
    assert parse_query("Sokos to Kinopalatsi, I have a bus to catch", twin).objective == "shortest"
    assert parse_query("Sokos to Kinopalatsi, fine going slightly out of my way for good reception", twin).objective == "balanced"
    _refuses(twin, "Sokos to Kinopalatsi, every second street", "second")  # no idiom: a unit-like word


# ---------------------------------------------------------------- batch 12 of development set 6
def test_technical_field_forms(twin):
    r = parse_query("src: Sokos, dst: Kinopalatsi, obj: coverage, T = -93 dBm", twin)
    assert (r.landmarks, r.objective, r.threshold_dbm) == ({"start": "Sokos", "end": "Kinopalatsi"}, "coverage", -93.0)
    assert parse_query("A* on the inverse-signal cost, Sokos to Kinopalatsi", twin).objective == "inverse-signal"
    assert parse_query("Sokos to Kinopalatsi, the widest objective", twin).objective == "widest"
    _refuses(twin, "Sokos to Kinopalatsi, obj: prettiest", "prettiest")
    _refuses(twin, "Sokos to Kinopalatsi using Dijkstra", "dijkstra")  # a method alone: which cost, is not said


def test_non_native_forms(twin):
    assert parse_query("Sokos to Kinopalatsi, signal never weaker as -91 dBm", twin).threshold_dbm == -91.0
    assert parse_query("Sokos to Kinopalatsi, best signal, 15 percent more long at most", twin).max_detour == pytest.approx(0.15)
    r = parse_query("me at Sokos, want to Kinopalatsi, fast", twin)
    assert r.landmarks == {"start": "Sokos", "end": "Kinopalatsi"}
    r = parse_query("sokos 2 kinopalatsi, fastest", twin)
    assert r.landmarks == {"start": "Sokos", "end": "Kinopalatsi"}
    _refuses(twin, "from Sokos to Kinopalatsi, I have 2 dogs")  # "2" before no place's word stays a number


def test_reporting_all_the_way_is_coverage(twin):
    assert parse_query("Sokos to Kinopalatsi, my tracker keeps syncing the whole walk", twin).objective == "coverage"


# ---------------------------------------------------------------- batch 14 of development set 6
def test_signal_at_one_place_refuses_and_at_the_end_is_no_role(twin):
    _refuses(twin, "from Sokos to Kinopalatsi, I need strong reception at the destination", "one place")
    _refuses(twin, "from Sokos to Kinopalatsi, any route, good signal when I arrive", "one place")
    r = parse_query("from Sokos to Kinopalatsi, in the end the strongest signal", twin)  # "in the end": no destination
    assert r.landmarks["end"] == "Kinopalatsi" and r.objective == "inverse-signal"


def test_priorities_in_order_and_maximal(twin):
    assert parse_query("Sokos to Kinopalatsi, coverage first, speed second", twin).objective == "inverse-signal"
    assert parse_query("Sokos to Kinopalatsi, distance first and reception next", twin).objective == "shortest"
    assert parse_query("Sokos to Kinopalatsi, maximal reception", twin).objective == "inverse-signal"
    _refuses(twin, "Sokos to Kinopalatsi, Forum first, speed second")  # a place first: no priority of two asks


def test_an_avoid_list_ends_at_a_clause_of_filler(twin):
    r = parse_query("Sokos to Kinopalatsi, avoid Forum and keep good signal", twin)
    assert [a["name"] for a in r.avoid][:1] == ["Forum"] and r.objective == "inverse-signal"
    _refuses(twin, "Sokos to Kinopalatsi, avoid and keep good signal", "missing")  # no place at all after "avoid"
