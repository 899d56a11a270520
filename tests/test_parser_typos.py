"""The reader's typo-tolerant word matcher (ctmap.semantic.typos) and what it lets the reader read.

Each correction is checked against an independent reference: the intended word written out by hand.
The cases that must NOT match are real words one edit from a vocabulary word ("though" is not
"through"), words too short to tell, landmark words, and words one edit from two different words.
"""

import pytest

from ctmap.semantic.parser import parse_query
from ctmap.semantic.typos import TARGETS, correct_text, correct_word, distance1, edit1, expand_shorthand
from parser_eval import helsinki_reader_twin


@pytest.fixture(scope="module")
def twin():
    return helsinki_reader_twin()


@pytest.mark.parametrize("a,b,kind", [("signl", "signal", "drop"), ("signall", "signal", "add"),
                                      ("sigmal", "signal", "change"), ("singal", "signal", "swap"),
                                      ("signal", "signal", None), ("sginla", "signal", None), ("sig", "signal", None)])
def test_one_edit(a, b, kind):
    assert edit1(a, b) == kind and distance1(a, b) == (kind is not None) and distance1(b, a) == (kind is not None)


@pytest.mark.parametrize("typed,meant", [
    ("stongest", "strongest"), ("singal", "signal"), ("shortst", "shortest"), ("recieve", "receive"),
    ("recpetion", "reception"), ("covrage", "coverage"), ("avoidng", "avoiding"), ("signl", "signal"),
    ("aviod", "avoid"), ("quickets", "quickest"), ("conection", "connection"), ("fastes", "fastest"),
    ("nevr", "never"), ("zoens", "zones"), ("grat", "great"),
])
def test_typos_of_the_vocabulary_are_read_as_their_word(typed, meant):
    assert correct_word(typed) == meant


@pytest.mark.parametrize("word", [
    "though", "throughout", "table", "shopping", "fever", "string", "round", "ever", "last", "east", "talking",
    "work", "void", "ones", "master", "stranger", "suffering", "closing",  # real words one edit from a target
    "fest", "ded", "sig",  # too short to tell
    "stronk1", "strong-",  # not a plain word
])
def test_real_words_and_short_words_are_not_typos(word):
    assert correct_word(word) == word


def test_known_and_landmark_words_are_never_corrected():
    assert correct_word("singal", known={"singal"}) == "singal"
    assert correct_word("singal", protected={"singal"}) == "singal"


def test_a_word_one_edit_from_two_different_words_is_left_as_typed():
    two = frozenset({"xbcdef", "abcdef"})  # "bbcdef" is one change from each; no common family
    assert correct_word("bbcdef", targets=two) == "bbcdef"
    family = frozenset({"fastest", "faster"})  # one family: read as the longer
    assert correct_word("fastes", targets=family) == "fastest"


def test_every_target_is_a_plain_word_of_five_letters_or_more():
    assert all(t.isalpha() and len(t) >= 5 for t in TARGETS)


def test_correct_text_reports_each_fix_and_uses_the_next_word_for_short_ones():
    text, fixes = correct_text("no ded zones, stongest singal, ded end")
    assert text == "no dead zones, strongest signal, ded end"
    assert fixes == [("ded", "dead"), ("stongest", "strongest"), ("singal", "signal")]


def test_shorthand():
    assert expand_shorthand("frm a w/ best signal thru b pls") == "from a with best signal through b please"
    assert expand_shorthand("u. kaleva bar w/o stairs") == "u. kaleva bar without stairs"


@pytest.mark.parametrize("text,objective", [
    ("from Kaivotalo to Carlton with the stongest singal", "inverse-signal"),
    ("from Kaivotalo to Carlton, fastst route", "shortest"),
    ("from Kaivotalo to Carlton, no ded zones", "coverage"),
    ("frm Kaivotalo to Carlton w/ strongest signl", "inverse-signal"),
])
def test_the_reader_reads_typos_and_says_so(twin, text, objective):
    r = parse_query(text, twin)
    assert r.objective == objective and r.landmarks == {"start": "Kaivotalo", "end": "Carlton"}
    assert any(n.startswith("read '") for n in r.assumed) or "w/" in text


def test_a_typo_of_avoid_still_names_the_area(twin):
    r = parse_query("from Forum to Kappeli, avoidng Stockmann", twin)
    assert [a["name"] for a in r.avoid] == ["Stockmann"]


def test_a_real_word_near_a_target_changes_nothing(twin):
    # "shopping" is not "stopping" (a via point), "talking" not "walking", "ever" not "never"
    r = parse_query("from Forum to Kappeli, I'm talking on the phone, best signal ever", twin)
    assert r.objective == "inverse-signal" and r.via == []


@pytest.mark.parametrize("text,threshold,detour", [
    ("from Forum to Carlton, never bellow -90 dBm", -90.0, None),  # "bellow" is a word, but not before a number
    ("from Forum to Carlton, stay above -90 dmb", -90.0, None),
    ("from Forum to Carlton, signal atleast -90 dBm", -90.0, None),
    ("from Forum to Carlton, no more then 20% longer", None, 0.2),
    ("from Forum to Carlton, at most 20 precent longer", None, 0.2),
])
def test_typos_in_floors_and_limits(twin, text, threshold, detour):
    r = parse_query(text, twin)
    assert (r.threshold_dbm, r.max_detour) == (threshold, pytest.approx(detour) if detour else None)


def test_before_a_number_only_comparators_are_read():
    assert correct_text("bellow -90")[0] == "below -90"
    assert correct_text("bellow loudly")[0] == "bellow loudly"
