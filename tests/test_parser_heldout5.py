"""The fifth held-out set of issue #20 (tests/data/parser_heldout5.jsonl): 100 phrasings (91
well-formed, 9 malformed) written on 2026-12-22 by a helper who never read or ran the reader, before
that day's reader branch was merged; scored once before and once after it, counts only
(benchmarks/parser_heldout.py):

- before (main 2ccdc11): 82/100 right, 1 wrong (a point off the map answered), 17 refused;
- after (reader branch 8afc18d): 87/100 right (87.0 %, Wilson 95 % CI 79.0-92.2), 2 wrong (a floor in
  "-90 kg" read as dBm; a point off the map answered), 11 refused.

Its two wrong answers were then read and fixed by general rules (a unit after a unitless floor
refuses; a point off the map refuses, naming it), so from here it is development data: 89/100, 0
wrong (99/100 after the endpoint-role and phrasing rules of development set 4). The issue's goal (>= 95 % on a set the reader has not seen, 0 wrong) is not met; this guards
what the reader reaches.
"""

import pytest

from parser_eval import DATA, helsinki_reader_twin, read_set, score


@pytest.fixture(scope="module")
def result():
    return score(helsinki_reader_twin(), read_set(DATA / "parser_heldout5.jsonl"))


def test_heldout5_no_wrong_answers(result):
    assert result["counts"]["wrong"] == 0, [r for r in result["rows"] if r[1] == "wrong"]


def test_heldout5_right_at_least_as_measured(result):
    assert result["counts"]["right"] >= 99, result["counts"]


def test_heldout5_malformed_refusals_name_the_problem(result):
    assert result["counts"].get("unclear", 0) == 0, result["counts"]
