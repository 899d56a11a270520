"""Endpoint roles said in free sentences (ctmap.semantic.roles): read where a place follows the cue, and
refused, naming the problem, where one is missing or unknown (never guessed)."""

import pytest

from ctmap.errors import NotUnderstood
from ctmap.semantic.parser import parse_query
from parser_eval import find_landmark, helsinki_reader_twin


@pytest.fixture(scope="module")
def twin():
    return helsinki_reader_twin()


def _ends(twin, req):
    return req.landmarks.get("start"), req.landmarks.get("end")


@pytest.mark.parametrize("q,start,end", [
    ("Sokos is where I'm currently at, Forum is where I'm going", "Sokos", "Forum"),
    ("my start is Forum, my destination is Sokos", "Forum", "Sokos"),
    ("I want to visit Forum from Sokos", "Sokos", "Forum"),
    ("Kappeli, coming from Vltava", "Vltava", "Kappeli"),
])
def test_role_cues_read(twin, q, start, end):
    assert _ends(twin, parse_query(q, twin)) == (start, end)


def test_arrow_chain_middle_places_are_via_points_in_order(twin):
    req = parse_query("Ateneum \u27a1\ufe0f Sokos \u27a1\ufe0f Forum \u27a1\ufe0f Vltava", twin)
    assert _ends(twin, req) == ("Ateneum", "Vltava")
    want = [tuple(float(v) for v in find_landmark(twin, n).cell_m) for n in ("Sokos", "Forum")]
    assert [tuple(p) for p in req.via] == want


@pytest.mark.parametrize("q,word", [
    ("Forum is where I'm headed", "start"),                        # no start
    ("my friends are at the harbour, I'm at Forum", "harbour"),   # an unknown place after the cue
    ("my friends are at Forum and my family is at Sokos", "more than one end"),
    ("Forum to Sokos, the paper is great", "paper"),               # the paper named in a way not read: never ignored
    ("from Forum to Sokos, my battery is at 150%", "150"),        # not a battery level: a number unread
    ("from 100 m east, 50 m south to Forum", "100 m east"),       # only east/north offsets are points
    ("Kappeli - Forum - Sokos", "kappeli"),                        # two dashes: not an endpoint pair
])
def test_role_cues_refuse_naming_the_problem(twin, q, word):
    with pytest.raises(NotUnderstood) as e:
        parse_query(q, twin)
    assert word in str(e.value).lower()


def test_detour_factor_and_minus_floor(twin):
    req = parse_query("from Forum to Sokos, best signal, detour limit 1.5x", twin)
    assert req.objective == "inverse-signal" and req.max_detour == pytest.approx(0.5)
    req = parse_query("from Forum to Sokos staying above minus 95 dBm", twin)
    assert req.threshold_dbm == -95.0


def test_floor_below_any_receiver_refuses(twin):
    with pytest.raises(NotUnderstood) as e:
        parse_query("Forum to Kappeli, signal above -200 dBm", twin)
    assert "-200" in str(e.value)
    assert parse_query("Forum to Kappeli, signal above -150 dBm", twin).threshold_dbm == -150.0
