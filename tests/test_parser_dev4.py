"""Development set 4 of issue #20 (tests/data/parser_dev4.jsonl): 311 phrasings written on 2026-12-22 for
the failure families of held-out set 6 (endpoint roles in free sentences, arrows and dashes, "the paper",
the worst-case signal, hemisphere-first and bracketed lat/lon, "minus 95 dBm", detour factors, via chains,
"stays off" / "both", asides, "N m east, M m north"), each a phrasing of its own, 63 of them malformed.

Written in eleven batches, each scored before the rules for it were written (each after the rules for the
one before): 17/51 right (1 wrong, 31 refused, 2 refusals not naming the problem; reader2 797869a), then
23/26, 23/26, 22/26, 23/26, 19/26, 21/26, 20/26, 23/26, 24/26 and 22/26 right, 0 wrong in the first nine of
those ten (the tenth answered "signal above -200 dBm", which now refuses: below any receiver's sensitivity) (in the seventh, one case
labelled malformed, "Forum -> Kappeli -> Forum -> Sokos", passes Forum twice, which the reader reads
right; it was relabelled). After: 310/311, 0 wrong; "Kappeli to Sokos and back is not needed" still
refuses ("and back" reads as a round trip). This guards it: no wrong answer, and no fewer right.
"""

import pytest

from parser_eval import DATA, helsinki_reader_twin, read_set, score


@pytest.fixture(scope="module")
def result():
    return score(helsinki_reader_twin(), read_set(DATA / "parser_dev4.jsonl"))


def test_dev4_no_wrong_answers(result):
    assert result["counts"]["wrong"] == 0, [r for r in result["rows"] if r[1] == "wrong"]


def test_dev4_right_at_least_as_measured(result):
    assert result["counts"]["right"] >= 310, [r for r in result["rows"] if r[1] != "right"]
