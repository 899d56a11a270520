"""Development set 4 of issue #20 (tests/data/parser_dev4.jsonl): 207 phrasings written on 2026-12-22 for
the failure families of held-out set 6 (endpoint roles in free sentences, arrows and dashes, "the paper",
the worst-case signal, hemisphere-first and bracketed lat/lon, "minus 95 dBm", detour factors, via chains,
"stays off" / "both", asides, "N m east, M m north"), each a phrasing of its own, 37 of them malformed.

Scored before the reader learned them: the first 51 at 17 right, 1 wrong, 31 refused, 2 refusals not
naming the problem (reader2 797869a); the next 26, written after the first rules, at 23 right, 0 wrong,
3 refused; a third 26 at 23 right, 0 wrong, 3 refused; a fourth 26 at 22 right, 0 wrong, 4 refused; a fifth 26
(10 malformed, on the new cues) at 23 right, 0 wrong, 3 refused; a sixth 26 at 19 right, 0 wrong, 7 refused
a seventh 26 at 21 right, 0 wrong, 3 refused, 1 refusal not naming the problem,
and one case labelled malformed that was not ("Forum -> Kappeli -> Forum -> Sokos" passes Forum twice, a
route the reader reads right; relabelled) (each batch written after the rules for the one before).
After: 207/207, 0 wrong ("I'm in X" is a
start cue unless a state follows: "I'm in a hurry", "in no rush"). This guards it: every case right, and no wrong answer.
"""

import pytest

from parser_eval import DATA, helsinki_reader_twin, read_set, score


@pytest.fixture(scope="module")
def result():
    return score(helsinki_reader_twin(), read_set(DATA / "parser_dev4.jsonl"))


def test_dev4_no_wrong_answers(result):
    assert result["counts"]["wrong"] == 0, [r for r in result["rows"] if r[1] == "wrong"]


def test_dev4_right_at_least_as_measured(result):
    assert result["counts"]["right"] >= 207, [r for r in result["rows"] if r[1] != "right"]
