"""Mechanisms of the offline reader added on branch reader7 (issue #20), each with a near miss that must still refuse.

Long queries: the place search over runs of words is bounded (a run longer than the landmarks' longest name by
:data:`ctmap.semantic.landmarks.SPAN_SLACK` names none) and each run scores only the landmarks its words could
match (:class:`ctmap.semantic.landmarks._NameIndex`), so the work grows linearly with the query's length.
"""

import random

import pytest

from ctmap.errors import CTMapError
from ctmap.semantic import landmarks as L
from ctmap.semantic.parser import parse_query
from parser_eval import helsinki_reader_twin


@pytest.fixture(scope="module")
def twin():
    return helsinki_reader_twin()


def _scored(twin, query):
    L.STATS.update(spans=0, scored=0)
    try:
        parse_query(query, twin)
        out = None
    except CTMapError as e:
        out = str(e)
    return dict(L.STATS), out


PLACE_LIKE = "uuden kamp blu kiven grand yrjo suora hut oil".split()


def test_long_query_work_grows_linearly(twin):
    counts = []
    for n in (40, 80, 160, 300):
        body = " ".join(PLACE_LIKE[i % len(PLACE_LIKE)] for i in range(n))
        stats, err = _scored(twin, f"Forum to Kappeli, {body}")
        assert err is not None and "did not understand 'uuden kamp" in err  # refused, naming the clause
        counts.append(stats)
    for a, b, k in zip(counts, counts[1:], (2, 2, 300 / 160)):
        assert b["spans"] <= 1.2 * k * a["spans"] + 50, counts  # a search over all runs would grow k*k times
        assert b["scored"] <= 1.2 * k * a["scored"] + 500, counts
    # each run scores a few landmarks, not all 350
    assert counts[-1]["scored"] <= 10 * counts[-1]["spans"], counts


def test_long_query_still_answered(twin):
    req = parse_query("From Forum to Kappeli " + "please " * 200 + "with the strongest signal", twin)
    assert req.objective == "inverse-signal"
    with pytest.raises(CTMapError, match="longer than 2000 characters"):
        parse_query("From Forum to Kappeli " + "please " * 400, twin)


def test_candidates_hold_every_landmark_that_scores(twin):
    """Independent reference: the full scan. A landmark left out of the candidates must score 0."""
    lms = twin.landmarks
    idx = L._index(lms)
    rng = random.Random(7)
    queries = ["the station", "kaisa talo", "kaisatalo", "centralstation", "porthaina", "stokman", "hotel torni",
               "cafe", "museum", "main library", "the park", "esplanade", "xyzzy", "walk up", "building a"]
    for lm in rng.sample(lms, 60):
        name = L.normalize(lm.name)
        queries.append(name)
        if len(name) > 6:
            k = rng.randrange(1, len(name) - 1)
            queries.append(name[:k] + name[k + 1:])  # a letter left out
            queries.append(name[:k] + name[k + 1] + name[k] + name[k + 2:])  # two swapped
    for q in queries:
        toks = L._tokens(q)
        while toks and toks[0] in L.ARTICLES:
            toks = toks[1:]
        cands = idx.candidates(toks)
        missed = [lm.name for i, lm in enumerate(lms) if i not in cands and L.landmark_score(q, lm) > 0]
        assert not missed, (q, missed)


def test_run_longer_than_any_name_matches_none(twin):
    limit = L.max_span_words(twin.landmarks)
    assert L.match_landmark("kappeli " * (limit + 1), twin.landmarks) is None
    assert L.match_landmark("kappeli", twin.landmarks).name == "Kappeli"


def _read(twin, q):
    try:
        r = parse_query(q, twin)
        return r.objective, r.threshold_dbm, [a["name"] if isinstance(a, dict) else a.name for a in r.avoid]
    except CTMapError as e:
        return "refused", str(e), None


@pytest.mark.parametrize("tail,objective,threshold", [
    # cells with no signal as somewhere not to walk: the coverage objective at the default floor, no area avoided
    ("avoid cells with no signal", "coverage", None),
    ("avoid no-coverage cells as much as possible", "coverage", None),
    ("without walking through dead zones", "coverage", None),
    ("I don't want to pass through any cells with no signal", "coverage", None),
    # the metres there minimised
    ("the fewest metres in cells with no signal", "coverage", None),
    ("as little walking outside coverage as possible", "coverage", None),
    ("minimise the distance where I'd have no coverage", "coverage", None),
    ("the least amount of walking where the signal is weaker than -105 dBm", "coverage", -105.0),
    ("keep it at or above -85 dBm the whole way", "coverage", -85.0),
    # the weakest point said to be decent: widest
    ("the weakest point of the route should still be decent", "widest", None),
    ("the worst signal anywhere on the route should still be decent", "widest", None),
    ("run it the way the reference paper does", "paper", None),
    ("a good compromise between a short route and a strong signal", "balanced", None),
    ("weighing walking distance against connectivity", "balanced", None),
    ("the least amount of walking", "shortest", None),
    # dev7 batch 1
    ("following the paper's approach", "paper", None),
    ("I'd rather not walk through areas with bad coverage", "coverage", None),
    ("staying clear of dead spots", "coverage", None),
    ("minimising the stretch where my phone would have no bars", "coverage", None),
    ("the signal at its weakest should be as good as it gets", "widest", None),
    ("the best balance between short and well covered", "balanced", None),
    ("keep the route entirely inside coverage", "coverage", None),
    ("least amount of walking where the RSS drops below -100 dBm", "coverage", -100.0),
    # dev7 batch 2
    ("with the lowest exposure to dead zones", "coverage", None),
    ("spend as little time as possible with no reception", "coverage", None),
    ("the weakest bit of signal along the way should be good", "widest", None),
    ("minimise how far I walk with no signal", "coverage", None),
    ("route should never have signal lower than -90 dBm", "coverage", -90.0),
    ("please don't take me through any dead areas", "coverage", None),
])
def test_reader7_objective_families(twin, tail, objective, threshold):
    got = _read(twin, f"Forum to Kappeli, {tail}")
    assert got[:2] == (objective, threshold) and got[2] == [], got


@pytest.mark.parametrize("tail,named", [
    ("avoid cells with no name", "cells with no name"),  # an area that is no place, still refused by name
    ("the weakest point of the route should be avoided", "weakest"),
    ("weighing walking distance against Stockmann", "weighing walking distance against"),
    ("keep it at or above -85 kg the whole way", "-85 kg"),
    ("the least amount of walking where the signal is weaker than -105 kg", "-105 kg"),
    # a floor beside a balance of length and signal stays refused by policy (ask for one)
    ("a compromise between a short route and a strong signal with nothing under -97 dBm", "contradictory"),
    ("the weakest point should still be decent but short", "at once"),
    ("following the paper's vibe", "paper's"),  # the paper named in words no table reads: refused, not ignored
    ("avoiding the unicorn", "unicorn"),  # two letters more than "union" is no typo of 'Western Union'
    ("with the lowest exposure to Stockmann", "lowest"),
    ("route should never have signal lower than -90 kg", "-90 kg"),
    ("minimise how far I walk", "minimise how far i walk"),
])
def test_reader7_near_misses_refuse(twin, tail, named):
    got = _read(twin, f"Forum to Kappeli, {tail}")
    assert got[0] == "refused" and named in got[1].lower(), got


def test_going_to_after_a_comma_is_the_destination(twin):
    req = parse_query("I'm at Kilpiveistos, going to Café Strindberg, shortest", twin)
    assert (req.landmarks["start"], req.landmarks["end"], req.objective) == ("Kilpiveistos", "Café Strindberg", "shortest")
    with pytest.raises(CTMapError, match="destination"):
        parse_query("I'm at Kilpiveistos, going to need a coffee", twin)
    # "please don't take me through Stockmann" is still an area to avoid
    assert _read(twin, "Forum to Kappeli, please don't take me through Stockmann")[2] == ["Stockmann"]


def test_typo_leaving_letters_out_still_matches(twin):
    assert L.match_landmark("stokman", twin.landmarks).name == "Stockmann"
    assert L.match_landmark("unicorn", twin.landmarks) is None
